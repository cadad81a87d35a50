"""Run under `torchrun --standalone --nproc_per_node 2`: each rank reads one epoch of
WindowDataset (rank and world size from the gloo process group) through a DataLoader with 2
workers, takes a few DDP steps of a small model on what it reads, and writes the window ids it
was served, in order, to OUT/rank<r>.json (checked against the Rust order by
tests/tests/e2e/python_torch.rs).

Usage: ddp_order.py SHARDS OUT SEED EPOCH
"""

import json
import sys
from pathlib import Path

import torch
import torch.distributed as dist
from torch.nn.parallel import DistributedDataParallel as DDP
from torch.utils.data import DataLoader

from wamdata.torch import WindowDataset


def main():
    shards, out, seed, epoch = sys.argv[1], Path(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4])
    dist.init_process_group("gloo")
    rank = dist.get_rank()
    torch.manual_seed(0)
    ds = WindowDataset(shards, seed=seed, epoch=epoch, batch_size=4)
    loader = DataLoader(ds, batch_size=4, num_workers=2)
    model = DDP(torch.nn.Linear(2 * 80, 32 * 80))
    opt = torch.optim.AdamW(model.parameters(), lr=1e-3)
    windows, index, steps = [], [], 0
    for batch in loader:
        windows += [int(k) for k in batch["window"]]
        index += [int(k) for k in batch["index"]]
        if steps < 3:  # a few real DDP steps (gradients all-reduced over gloo)
            x = torch.cat([batch["state"], batch["state_mask"].float()], dim=1)
            pred = model(x).view(-1, 32, 80)
            m = batch["action_mask"].float()
            loss = ((pred - batch["actions"]) ** 2 * m).sum() / m.sum().clamp(min=1)
            opt.zero_grad()
            loss.backward()
            opt.step()
            steps += 1
    (out / f"rank{rank}.json").write_text(
        json.dumps({"rank": rank, "windows": windows, "index": index, "ddp_steps": steps})
    )
    dist.barrier()
    dist.destroy_process_group()


if __name__ == "__main__":
    main()
