# Lightning DDP. On CPUs (gloo) as is; on GPUs: trainer=ddp trainer.accelerator=gpu trainer.devices=N [trainer.num_nodes=M]
# (one process per device on each node, started by torchrun or SLURM: docs/training.md, "Several machines")
defaults:
  - cpu
  - _self_
strategy: ddp
devices: 2
num_nodes: 1
use_distributed_sampler: false   # EpochSampler shards by rank itself (resumable)
