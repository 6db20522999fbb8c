"""The displacement networks (torch): WMINet as published, its heading-invariant variant, D-Net.

WMINet (Versano & Klein): separate 2D-conv heads for the accelerometer and gyroscope windows (two
conv layers each, ReLU), concatenation, a third conv, flatten, FC 512 -> FC 32 -> the window's five
(dx, dy) displacements in the navigation frame. The paper leaves kernel sizes, channels and the image
layout open. Choices here (all in ``WMINetConfig``):

- layout: a window of 120 samples x 3 axes is a one-channel image of height 120 (time) and width 3
  (axes); the first kernel spans 5 samples and all 3 axes (a spinning sensor moves the signal
  between its in-plane axes, so features must mix them), later kernels run along time only
  (5 and 3 samples), all with stride 2 in time;
- channels 8 and 16 in each head, 32 after concatenation, which keeps the model under 1 M
  multiply-accumulates per window (CPU inference above 20k windows/s at batch 1024 on 2 cores);
- fixed input scaling (specific force / g, angular rate / 10 rad/s) so one learning rate suits both
  heads; the paper fed raw values, ``input_scaling: false`` restores that.

D-Net (MoRPINet's distance network) follows ``../shared/data/morpinet/README.md`` exactly.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import torch
from torch import nn

from wmigraph.frames import G_MPS2

GYRO_SCALE_RADPS = 10.0


@dataclass
class WMINetConfig:
    window: int = 120
    steps: int = 5
    head_channels: tuple[int, int] = (8, 16)
    merge_channels: int = 32
    kernel_time: int = 5
    fc: tuple[int, int] = (512, 32)
    input_scaling: bool = True
    heading_invariant: bool = False  # True: wheel-frame output plus a log-variance per output

    def to_dict(self) -> dict:
        return asdict(self)


def _head(cfg: WMINetConfig) -> nn.Sequential:
    c1, c2 = cfg.head_channels
    k = cfg.kernel_time
    return nn.Sequential(
        nn.Conv2d(1, c1, (k, 3), stride=(2, 1), padding=(k // 2, 0)),
        nn.ReLU(),
        nn.Conv2d(c1, c2, (k, 1), stride=(2, 1), padding=(k // 2, 0)),
        nn.ReLU(),
    )


class WMINet(nn.Module):
    """Input: acc (B, window, 3) [m/s^2], gyr (B, window, 3) [rad/s].

    Output: (B, steps, 2) displacements [m] (nav frame, or wheel frame for the heading-invariant
    variant); the heading-invariant variant also returns (B, steps, 2) log-variances [log m^2].
    """

    def __init__(self, cfg: WMINetConfig | None = None):
        super().__init__()
        self.cfg = cfg = cfg or WMINetConfig()
        self.acc_head, self.gyr_head = _head(cfg), _head(cfg)
        self.merge = nn.Sequential(
            nn.Conv2d(2 * cfg.head_channels[1], cfg.merge_channels, (3, 1), stride=(2, 1), padding=(1, 0)),
            nn.ReLU(),
        )
        with torch.no_grad():
            n_flat = self._features(torch.zeros(1, cfg.window, 3), torch.zeros(1, cfg.window, 3)).shape[1]
        n_out = cfg.steps * 2 * (2 if cfg.heading_invariant else 1)
        self.fc = nn.Sequential(
            nn.Linear(n_flat, cfg.fc[0]),
            nn.ReLU(),
            nn.Linear(cfg.fc[0], cfg.fc[1]),
            nn.ReLU(),
            nn.Linear(cfg.fc[1], n_out),
        )

    def _features(self, acc, gyr):
        if self.cfg.input_scaling:
            acc, gyr = acc / G_MPS2, gyr / GYRO_SCALE_RADPS
        h = torch.cat([self.acc_head(acc.unsqueeze(1)), self.gyr_head(gyr.unsqueeze(1))], dim=1)
        return self.merge(h).flatten(1)

    def forward(self, acc, gyr):
        out = self.fc(self._features(acc, gyr))
        steps = self.cfg.steps
        if self.cfg.heading_invariant:
            return out[:, : 2 * steps].view(-1, steps, 2), out[:, 2 * steps :].view(-1, steps, 2)
        return out.view(-1, steps, 2)


class DNet(nn.Module):
    """MoRPINet's distance network. Input (B, 24, 6): specific force [m/s^2] then rate [rad/s].

    Output: (B,) horizontal distance over the window [m].
    """

    def __init__(self, window: int = 24):
        super().__init__()
        self.window = window
        self.conv = nn.Sequential(nn.Conv1d(6, 7, kernel_size=2), nn.ReLU())
        n_conv = 7 * (window - 1)
        self.dropout_conv = nn.Dropout(0.1)
        self.mlp = nn.Sequential(
            nn.Linear(n_conv + 6 * window, 512),
            nn.Dropout(0.5),
            nn.LayerNorm(512),
            nn.ReLU(),
            nn.Linear(512, 32),
            nn.Dropout(0.5),
            nn.LayerNorm(32),
            nn.ReLU(),
            nn.Linear(32, 1),
        )

    def forward(self, x):
        x = x.transpose(1, 2)  # (B, 6, window)
        h = self.dropout_conv(self.conv(x).flatten(1))
        return self.mlp(torch.cat([h, x.flatten(1)], dim=1)).squeeze(1)


def wheelbase_residual(pred1, pred2, start1, start2, wheelbase_m):
    """Paper eq. for the wheelbase constraint, per step: d - ||p1 - p2|| with p updated by predictions.

    pred*: (B, steps, 2) nav-frame displacements; start*: (B, 2) positions at the window start.
    """
    p1 = start1.unsqueeze(1) + torch.cumsum(pred1, dim=1)
    p2 = start2.unsqueeze(1) + torch.cumsum(pred2, dim=1)
    return wheelbase_m - torch.linalg.norm(p1 - p2, dim=-1)


def wc_loss(pred1, pred2, target1, target2, start1, start2, wheelbase_m, weights=(0.5, 0.4, 0.1)):
    """WMINet+WC loss J = a MSE1 + b MSE2 + c L_d, with L_d the mean squared wheelbase residual.

    Squared rather than absolute: it is smooth at zero (the absolute value's gradient flips sign
    there and makes the term chatter), and in m^2 like the two MSE terms it is weighted against.
    """
    a, b, c = weights
    mse1 = torch.mean((pred1 - target1) ** 2)
    mse2 = torch.mean((pred2 - target2) ** 2)
    ld = torch.mean(wheelbase_residual(pred1, pred2, start1, start2, wheelbase_m) ** 2)
    return a * mse1 + b * mse2 + c * ld, {"mse1": mse1.item(), "mse2": mse2.item(), "ld": ld.item()}


def gaussian_nll(mean, log_var, target):
    """Gaussian negative log-likelihood with a predicted log-variance per output (constant dropped)."""
    log_var = torch.clamp(log_var, -20.0, 5.0)
    return torch.mean(0.5 * (log_var + (target - mean) ** 2 * torch.exp(-log_var)))


class Ensemble(nn.Module):
    """Independently trained members of one model type (other seeds, and where the seed draws
    them other validation recordings), averaged. A (mean, log-variance) output becomes the
    mixture's: the mean of the means and log(mean variance + the means' spread), so disagreement
    reads as uncertainty."""

    def __init__(self, members: list[nn.Module]):
        super().__init__()
        if not members:
            raise ValueError("an ensemble needs at least one member")
        self.members = nn.ModuleList(members)

    def forward(self, *args):
        outs = [m(*args) for m in self.members]
        if isinstance(outs[0], tuple):
            mean = torch.stack([o[0] for o in outs])
            var = torch.stack([torch.exp(o[1]) for o in outs])
            return mean.mean(0), torch.log(var.mean(0) + mean.var(0, unbiased=False))
        return torch.stack(outs).mean(0)
