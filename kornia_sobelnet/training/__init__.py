"""Lightning training of both stages (needs the ``train`` extra: pytorch-lightning, hydra-core)."""
