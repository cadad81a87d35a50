"""A small PyTorch model trained on a shard set through WindowDataset and a DataLoader: a
real training loop (AdamW, masked MSE on the trainer-normalised action chunk from a tiny
convolutional encoding of the first frame and the normalised state). Prints
`loss <mean of the first 20 steps> <mean of the last 20 steps>`.

Usage: train_small.py SHARDS STEPS
"""

import sys
import time

import torch
from torch import nn
from torch.utils.data import DataLoader

from wamdata.torch import WindowDataset


class Policy(nn.Module):
    def __init__(self):
        super().__init__()
        self.vision = nn.Sequential(
            nn.Conv2d(3, 16, 5, stride=4), nn.ReLU(), nn.Conv2d(16, 32, 3, stride=2), nn.ReLU(),
            nn.AdaptiveAvgPool2d(1), nn.Flatten(),
        )
        self.head = nn.Sequential(nn.Linear(32 + 160, 256), nn.ReLU(), nn.Linear(256, 32 * 80))

    def forward(self, frame, state, state_mask):
        z = self.vision(frame)
        return self.head(torch.cat([z, state, state_mask], dim=1)).view(-1, 32, 80)


def main():
    shards, steps = sys.argv[1], int(sys.argv[2])
    torch.manual_seed(0)
    batch_size = 8
    ds = WindowDataset(shards, seed=0, batch_size=batch_size)
    loader = DataLoader(ds, batch_size=batch_size, num_workers=2, persistent_workers=False)
    model = Policy()
    opt = torch.optim.AdamW(model.parameters(), lr=1e-3, weight_decay=0.01)
    losses, epoch, t0 = [], 0, time.time()
    while len(losses) < steps:
        ds.set_epoch(epoch)
        for b in loader:
            frame = b["frames"][:, 0].permute(0, 3, 1, 2).float() / 255.0  # [B, 3, H, W]
            m = b["action_mask"].float()
            pred = model(frame, b["state"], b["state_mask"].float())
            loss = ((pred - b["actions"]) ** 2 * m).sum() / m.sum().clamp(min=1)
            opt.zero_grad()
            loss.backward()
            opt.step()
            losses.append(loss.item())
            if len(losses) == steps:
                break
        epoch += 1
    first, last = sum(losses[:20]) / 20, sum(losses[-20:]) / 20
    print(f"steps {len(losses)} epochs {epoch} seconds {time.time() - t0:.1f}")
    print(f"loss {first:.6f} {last:.6f}")


if __name__ == "__main__":
    main()
