"""The denoiser's conv trunk in inference form: a few large matrix products per step.

``ConvTrunk`` (``models.blocks``) is what trains: replicate-padded ``Conv1d`` layers on
``[B, C, T]``, each condition block concatenating the audio at its resolution. At a short line
that costs ~0.2 ms of oneDNN set-up per small convolution, far more than the arithmetic. Here the
same weights run time-major (``[rows, T, C]`` flattened to ``[rows * T, C]``):

* a k=3 conv is one ``index_select`` (im2col, whose row index also does the replicate padding)
  and one ``addmm``; the stride-2 conv and the stride-2 transposed conv are plain ``addmm`` on a
  reshaped view (their taps do not overlap);
* a condition block's audio half ``W_c * cond + b`` does not change from step to step, so it is
  computed once per clip (``ConditionTerms``) and enters every step as the ``addmm`` bias.

Rows of one batch may be different clips of different lengths (``RowLayout``): every row is held
at the longest padded length, and each row's im2col index clamps at that row's own boundary, so
frames past a clip's end are never read by the clip (the conv receptive field cannot leak).
Matrix products are row-independent (checked for the shapes used here by the batch test), so a
clip gives the same bits alone or in a batch. Same function as ``ConvTrunk`` to float rounding.
"""
from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F

from .models.blocks import Condition, Denoiser, padded_length


@dataclass(frozen=True)
class RowLayout:
    """Valid lengths of the trunk's rows (one row per clip sample and guidance pass)."""

    lengths: tuple[int, ...]     # model frames of each row
    levels: int

    @property
    def width(self) -> int:
        """Frames every row is held at: the longest padded length."""
        return max(padded_length(n, self.levels) for n in self.lengths)

    def conv_index(self, level: int, *, first: bool = False) -> torch.Tensor:
        """im2col rows of a k=3 replicate-padded conv at ``level``: for each row and frame, the
        flat source rows of its three taps, clamped at the row's own end. ``first``: the trunk's
        input, replicate-padded from the row's frame count (not from its padded length)."""
        t_l = self.width >> level
        t = torch.arange(t_l)
        taps = torch.stack([t - 1, t, t + 1], dim=1)                        # [T_l, 3]
        rows = []
        for r, n in enumerate(self.lengths):
            last = (n if first else padded_length(n, self.levels) >> level) - 1
            rows.append(taps.clamp(0, last) + r * t_l)
        return torch.cat(rows).reshape(-1)


def _conv3_weight(weight: torch.Tensor) -> torch.Tensor:
    """``Conv1d`` weight ``[Cout, Cin, 3]`` -> ``[3 * Cin, Cout]`` matching the im2col columns."""
    return weight.detach().permute(2, 1, 0).reshape(-1, weight.shape[0]).contiguous()


def _conv3(x: torch.Tensor, index: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor) -> torch.Tensor:
    """SiLU(k=3 conv) of time-major ``x [rows * T, C]``; ``bias`` is ``[Cout]`` or ``[rows * T, Cout]``."""
    cols = x.index_select(0, index).view(-1, weight.shape[0])
    return F.silu(torch.addmm(bias, cols, weight), inplace=True)


class _CondConv:
    """A condition block split into its motion half (run every step) and its audio half."""

    def __init__(self, conv: torch.nn.Conv1d, channels: int):
        w = conv.weight.detach()
        self.motion = _conv3_weight(w[:, :channels])
        self.audio = _conv3_weight(w[:, channels:])
        self.bias = conv.bias.detach()


class _Scale:
    """One down or up block: the strided (transposed) conv, a k=3 conv, a condition block."""

    def __init__(self, resample, conv: torch.nn.Conv1d, cond: _CondConv, up: bool):
        w = resample.weight.detach()
        if up:   # ConvTranspose1d [Cin, Cout, 2]: output frames 2j, 2j+1 from input frame j
            self.resample = w.permute(0, 2, 1).reshape(w.shape[0], -1).contiguous()
            self.resample_bias = resample.bias.detach().repeat(2)
        else:    # Conv1d [Cout, Cin, 2], stride 2: frames 2j, 2j+1 -> frame j
            self.resample = w.permute(2, 1, 0).reshape(-1, w.shape[0]).contiguous()
            self.resample_bias = resample.bias.detach()
        self.out_channels = conv.out_channels
        self.conv, self.conv_bias = _conv3_weight(conv.weight), conv.bias.detach()
        self.cond = cond


@dataclass
class ConditionTerms:
    """Per level, the audio halves of the condition blocks for every row, plus the indices."""

    layout: RowLayout
    terms: list[torch.Tensor]      # [rows * T_l, C_l] per condition block, in trunk order
    index: list[torch.Tensor]      # im2col index per level
    first_index: torch.Tensor      # the input conv's, reading each row's source row of h0


class FastTrunk:
    """``Denoiser.features`` (trunk + style) on time-major rows; built once per loaded model."""

    def __init__(self, model: Denoiser):
        trunk = model.trunk
        self.levels, self.skips = trunk.levels, trunk.skips
        chans = model.channels
        self.cond_in = _CondConv(trunk.cond_in.conv, chans[0])
        self.down = [_Scale(d.reduce, d.conv, _CondConv(cb.conv, c), up=False)
                     for d, cb, c in zip(trunk.down, trunk.down_cond, chans[1:])]
        self.up = [_Scale(u.expand, u.conv, _CondConv(cb.conv, c), up=True)
                   for u, cb, c in zip(trunk.up, trunk.up_cond, reversed(chans[:-1]))]
        self.style = None if model.style is None else model.style.weight.detach()
        self.width = chans[0]

    def _cond_blocks(self) -> list[tuple[_CondConv, int]]:
        """Condition blocks in trunk order with the level each runs at."""
        return ([(self.cond_in, 0)] + [(s.cond, i + 1) for i, s in enumerate(self.down)]
                + [(s.cond, self.levels - 1 - j) for j, s in enumerate(self.up)])

    def condition_terms(self, rows: list[Condition], source: list[int]) -> ConditionTerms:
        """``rows[r]``: trunk row r's condition (the null condition for an unguided pass);
        ``source[r]``: the row of the frame features it reads. Run once per sampling loop."""
        layout = RowLayout(tuple(c.n_frames for c in rows), self.levels)
        width = layout.width
        terms = []
        for block, level in self._cond_blocks():
            out = torch.zeros(len(rows), width >> level, block.bias.shape[0])
            done: dict[int, torch.Tensor] = {}
            for r, cond in enumerate(rows):
                if id(cond) not in done:
                    done[id(cond)] = self._audio_term(block, cond, level)
                out[r, : done[id(cond)].shape[0]] = done[id(cond)]
            terms.append(out.view(-1, out.shape[-1]))
        index = [layout.conv_index(level) for level in range(self.levels + 1)]
        shift = (torch.tensor(source) - torch.arange(len(rows)))[:, None] * width
        first = (layout.conv_index(0, first=True).view(len(rows), -1) + shift).reshape(-1)
        return ConditionTerms(layout, terms, index, first)

    def _audio_term(self, block: _CondConv, cond: Condition, level: int) -> torch.Tensor:
        """``W_c * cond + b`` of one clip at ``level``, replicate-padded at its own end."""
        a = cond.levels[level][0].T.contiguous()                              # [P_l, Cc]
        own = RowLayout((cond.n_frames,), self.levels).conv_index(level)
        return torch.addmm(block.bias, a.index_select(0, own).view(a.shape[0], -1), block.audio)

    def __call__(self, h0: torch.Tensor, ct: ConditionTerms, style: torch.Tensor | None) -> torch.Tensor:
        """Trunk features ``[rows, width, C0]`` (frames past each row's length are filler).

        ``h0 [R0, width, C0]``: frame features of the distinct rows (the guided and unguided
        passes share theirs); ``style [rows]``: style indices, or None.
        """
        width, n_rows = ct.layout.width, len(ct.layout.lengths)
        terms = iter(ct.terms)
        h = _conv3(h0.reshape(-1, h0.shape[-1]), ct.first_index, self.cond_in.motion, next(terms))
        encoded = [h]
        for i, s in enumerate(self.down):
            h = F.silu(torch.addmm(s.resample_bias, h.view(-1, s.resample.shape[0]), s.resample), inplace=True)
            h = _conv3(h, ct.index[i + 1], s.conv, s.conv_bias)
            h = _conv3(h, ct.index[i + 1], s.cond.motion, next(terms))
            encoded.append(h)
        for j, s in enumerate(self.up):
            level = self.levels - 1 - j
            h = F.silu(torch.addmm(s.resample_bias, h, s.resample), inplace=True).view(-1, s.out_channels)
            h = _conv3(h, ct.index[level], s.conv, s.conv_bias)
            h = _conv3(h, ct.index[level], s.cond.motion, next(terms))
            if self.skips:
                h = h.add_(encoded[level])
        h = h.view(n_rows, width, -1)
        if style is not None and self.style is not None:
            h = h + self.style[style][:, None, :]
        return h
