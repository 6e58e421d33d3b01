# Lightning DDP. On CPUs (gloo) as is; on GPUs: trainer=ddp trainer.accelerator=gpu trainer.devices=N [trainer.num_nodes=M]
defaults:
  - cpu
  - _self_
strategy: ddp
devices: 2
use_distributed_sampler: false   # EpochSampler shards by rank itself (resumable)
