"""Extra layers of the improved YOLO11 laser-spot detector, for Ultralytics 8.4.

The paper's detector is YOLO11n with three changes; this module holds the two
layers Ultralytics lacks and the hook that lets model YAMLs name them:

- ``DySample``: a learned, point-sampling 2x upsampler that replaces the neck's
  two ``nn.Upsample`` stages (Liu, Lu, Fu, Cao, "Learning to Upsample by
  Learning to Sample", ICCV 2023).
- ``ASFFDetect``: Ultralytics' ``Detect`` head preceded by adaptive spatial
  feature fusion of the three pyramid levels (Liu, Huang, Wang, "Learning
  Spatial Fusion for Single-Shot Object Detection", arXiv:1911.09516, 2019).
- CBAM (Woo et al., ECCV 2018) after the backbone's C3k2 blocks is
  Ultralytics' own ``ultralytics.nn.modules.conv.CBAM``; ``register()`` only
  makes its name resolvable in YAMLs.

Call ``register()`` before building a model from one of the ``yolo11n-*.yaml``
files here. Checkpoints (``best.pt``) pickle these classes as
``ylgs_modules.DySample`` / ``ylgs_modules.ASFFDetect``, so loading one needs
this file importable (``training/`` on ``sys.path``; train.py arranges that).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn
from ultralytics.nn.modules import CBAM, Conv, Detect

__all__ = ("ASFF", "ASFFDetect", "CBAM", "DySample", "register")


class DySample(nn.Module):
    """DySample upsampler, 'lp' style with a static scope factor.

    Liu et al., "Learning to Upsample by Learning to Sample", ICCV 2023
    (https://arxiv.org/abs/2308.15085, reference code tiny-smart/dysample).

    Upsampling is resampling: every output pixel bilinearly samples the input
    at its own point, the regular (pixel-shuffle) position of that sub-pixel
    plus a learned offset. 'lp' ("linear then pixel-shuffle"): a 1x1 conv maps
    the C x H x W input to 2 * groups * scale^2 offset channels, scaled by the
    static scope factor 0.25 (which keeps neighbouring sampling points from
    overlapping) and added to the initial sub-pixel positions; pixel shuffle
    rearranges them into a (scale*H) x (scale*W) sampling grid per channel
    group, and ``F.grid_sample`` samples the input there. The offset conv
    starts near zero (std 1e-3), so at initialisation DySample is bilinear
    upsampling. Channels are unchanged (c2 = c1). Exports to ONNX GridSample
    (opset >= 16).

    Args:
        c1 (int): input (= output) channels; must be divisible by ``groups``.
        scale (int): upsampling factor (the paper's neck uses 2).
        groups (int): channel groups that share one set of offsets (paper: 4).
    """

    def __init__(self, c1: int, scale: int = 2, groups: int = 4):
        super().__init__()
        assert c1 % groups == 0, f"DySample: channels {c1} not divisible by groups {groups}"
        self.scale, self.groups = scale, groups
        self.offset = nn.Conv2d(c1, 2 * groups * scale * scale, 1)
        nn.init.normal_(self.offset.weight, 0.0, 0.001)
        nn.init.constant_(self.offset.bias, 0.0)
        self.register_buffer("init_pos", self._init_pos())

    def _init_pos(self) -> torch.Tensor:
        """Offsets (in input pixels) of the scale x scale sub-pixels from their input pixel's centre."""
        s, g = self.scale, self.groups
        h = (torch.arange(s, dtype=torch.float32) - (s - 1) / 2) / s  # s=2: [-0.25, 0.25]
        yy, xx = torch.meshgrid(h, h, indexing="ij")  # sub-pixel (i row, j column)
        pos = torch.stack((xx, yy)).reshape(2, 1, s * s)  # [x; y] for sub-pixel i*s+j
        return pos.repeat(1, g, 1).reshape(1, 2 * g * s * s, 1, 1)  # channel = coord*g*s*s + group*s*s + i*s + j

    def sample(self, x: torch.Tensor, offset: torch.Tensor) -> torch.Tensor:
        """Bilinearly sample ``x`` at the pixel-shuffled positions (pixel centres + ``offset``)."""
        b, _, h, w = offset.shape
        s, g = self.scale, self.groups
        offset = offset.reshape(b, 2, g * s * s, h, w)
        ys, xs = torch.meshgrid(
            torch.arange(h, dtype=x.dtype, device=x.device) + 0.5,
            torch.arange(w, dtype=x.dtype, device=x.device) + 0.5,
            indexing="ij",
        )
        coords = torch.stack((xs, ys)).view(1, 2, 1, h, w)  # input pixel centres, x then y
        normalizer = torch.tensor([w, h], dtype=x.dtype, device=x.device).view(1, 2, 1, 1, 1)
        coords = 2 * (coords + offset) / normalizer - 1  # grid_sample's [-1, 1], align_corners=False
        coords = F.pixel_shuffle(coords.reshape(b, 2 * g * s * s, h, w), s)  # (b, 2*g, s*h, s*w)
        coords = coords.reshape(b, 2, g, s * h, s * w).permute(0, 2, 3, 4, 1).reshape(b * g, s * h, s * w, 2)
        out = F.grid_sample(
            x.reshape(b * g, -1, h, w), coords, mode="bilinear", padding_mode="border", align_corners=False
        )
        return out.reshape(b, -1, s * h, s * w)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Upsample ``x`` (B, C, H, W) to (B, C, scale*H, scale*W)."""
        return self.sample(x, self.offset(x) * 0.25 + self.init_pos)


class ASFF(nn.Module):
    """Adaptive spatial feature fusion for one pyramid level.

    Liu, Huang, Wang, "Learning Spatial Fusion for Single-Shot Object
    Detection", 2019 (https://arxiv.org/abs/1911.09516, reference code
    GOATmessi7/ASFF).

    For target level ``level`` with C_l channels, every other level is resized
    to C_l x H_l x W_l: a finer level by a stride-2 3x3 conv (for 4x, a 3x3
    stride-2 max pool first, as in the paper), a coarser level by a 1x1 conv
    then nearest upsampling. Each of the three maps is compressed to a
    ``compress``-channel weight map by a 1x1 conv; a 1x1 conv over their
    concatenation gives three logits per pixel, softmax over the levels gives
    weights alpha, beta, gamma (summing to 1), and the weighted sum goes
    through a 3x3 conv. Output: C_l x H_l x W_l, the target level's shape.

    Args:
        level (int): index of the target level in ``ch`` (0 = finest, P3).
        ch (list[int]): channels of all levels, finest first.
        compress (int): channels of each weight map (paper: 16).
    """

    def __init__(self, level: int, ch: list[int] | tuple[int, ...], compress: int = 16):
        super().__init__()
        self.level = level
        c = ch[level]
        resize = []
        for k, ck in enumerate(ch):
            if k == level:
                resize.append(nn.Identity())
            elif k < level:  # finer: downsample by 2**(level-k)
                pools = [nn.MaxPool2d(3, 2, 1) for _ in range(level - k - 1)]
                resize.append(nn.Sequential(*pools, Conv(ck, c, 3, 2)))
            else:  # coarser: channels here, nearest upsampling in forward
                resize.append(Conv(ck, c, 1))
        self.resize = nn.ModuleList(resize)
        self.weight = nn.ModuleList(Conv(c, compress, 1) for _ in ch)
        self.weight_levels = nn.Conv2d(compress * len(ch), len(ch), 1)
        self.expand = Conv(c, c, 3)

    def forward(self, xs: list[torch.Tensor]) -> torch.Tensor:
        """Fuse all levels ``xs`` (finest first) at this level's resolution."""
        size = xs[self.level].shape[-2:]
        feats = []
        for k, (x, m) in enumerate(zip(xs, self.resize)):
            y = m(x)
            if k > self.level:
                y = F.interpolate(y, size=size, mode="nearest")
            feats.append(y)
        logits = self.weight_levels(torch.cat([w(f) for w, f in zip(self.weight, feats)], 1))
        alpha = logits.softmax(1)
        fused = sum(f * alpha[:, k : k + 1] for k, f in enumerate(feats))
        return self.expand(fused)


class ASFFDetect(Detect):
    """YOLO detection head with adaptive spatial feature fusion (ASFF) in front.

    Liu, Huang, Wang, "Learning Spatial Fusion for Single-Shot Object
    Detection", 2019 (https://arxiv.org/abs/1911.09516).

    One ``ASFF`` block per level fuses P3, P4 and P5 into that level's shape;
    the fused maps then go through Ultralytics' unchanged ``Detect`` (DFL box
    branch and class branch). Because it subclasses ``Detect``, the detection
    loss, stride computation, validation, fusing and export all treat it as a
    standard detection head; the ONNX export keeps the ``Detect`` interface
    (output0 [1, 4 + nc, N], boxes cx, cy, w, h in input pixels, then class
    scores).

    Args are those of ``Detect``: nc, reg_max, end2end, ch.
    """

    def __init__(self, nc: int = 80, reg_max: int = 16, end2end: bool = False, ch: list[int] | tuple[int, ...] = ()):
        super().__init__(nc, reg_max, end2end, ch)
        self.asff = nn.ModuleList(ASFF(i, ch) for i in range(len(ch)))

    def forward(self, x: list[torch.Tensor]):
        """Fuse the levels, then run the standard Detect forward on the fused maps."""
        x = list(x)
        return super().forward([m(x) for m in self.asff])


def register() -> None:
    """Make ``CBAM``, ``DySample`` and ``ASFFDetect`` usable as module names in Ultralytics model YAMLs.

    Ultralytics 8.4's ``parse_model`` (ultralytics/nn/tasks.py) resolves a
    YAML module name with ``globals()[name]`` of ``ultralytics.nn.tasks``, so
    the classes are set as attributes of that module. ``CBAM`` and
    ``DySample`` then take the generic branch (arguments exactly as written in
    the YAML, output channels = input channels), which is what they need.

    The detection-head branch, which appends ``reg_max``, ``end2end`` and the
    input channel list to the arguments, tests ``m in frozenset({Detect,
    ...})`` with ``Detect`` looked up at call time, and a subclass is not a
    member. So ``parse_model`` is wrapped: while it builds a YAML whose head
    names ``ASFFDetect``, the ``Detect`` global of ``ultralytics.nn.tasks`` is
    bound to ``ASFFDetect`` and restored afterwards. Every other check
    (``isinstance(m, Detect)`` in DetectionModel, loss, export) sees the real
    ``Detect``, of which ``ASFFDetect`` is a subclass. No installed file is
    modified; calling ``register()`` again is harmless.
    """
    import ultralytics.nn.tasks as tasks

    tasks.CBAM = CBAM
    tasks.DySample = DySample
    tasks.ASFFDetect = ASFFDetect
    if getattr(tasks.parse_model, "_ylgs_wrapped", False):
        return
    original = tasks.parse_model

    def parse_model(d, ch, verbose=True):
        if not any(row[2] == "ASFFDetect" for row in d.get("head", [])):
            return original(d, ch, verbose)
        detect = tasks.Detect
        tasks.Detect = ASFFDetect
        try:
            return original(d, ch, verbose)
        finally:
            tasks.Detect = detect

    parse_model._ylgs_wrapped = True
    parse_model.__doc__ = original.__doc__
    parse_model.__wrapped__ = original
    tasks.parse_model = parse_model
