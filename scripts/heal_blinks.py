"""Build ``difface_usd/data/healed_blinks.npz``: the default head's eyeBlink targets, healed.

The shipped head's ``eyeBlinkLeft`` / ``eyeBlinkRight`` (MakeHuman Face Units) fold the small
triangles in the eye corners and stretch the row under the upper-lid crease 4.7x when the lid
closes; the corpus and the model inherit it (docs/characters.md, "Triangle health"). This script
finds, per target, the smallest smooth change of its offsets that keeps every skin triangle
oriented and every edge within ``--limit`` of its rest length along the closing path (blink
weights up to 1.15, alone and with the eye-look targets the corpus mixes in), with the lid
margin held where the target closes it. Penalty method, L-BFGS in float64 torch on one thread,
so the same head gives the same file.

    .venv/bin/python scripts/heal_blinks.py [--limit 2.7] [--min-area 0.15] [--out difface_usd/data/healed_blinks.npz]
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from difface_usd.assets import ARKIT_INDEX, default_head  # noqa: E402
from difface_usd.assets.healing import HEALED_PATH, HEALED_TARGETS, write_healed  # noqa: E402
from difface_usd.characters.health import unique_edges  # noqa: E402

BLINK_WEIGHTS = (0.25, 0.5, 0.75, 1.0, 1.15)        # the closing path, model overshoot included
CONTEXT_WEIGHTS = (0.5, 0.75, 1.0)
CONTEXTS = ("LookDown", "LookUp", "LookIn", "LookOut")   # eye{X}{Side} at 0.3, as in the corpus
CONTEXT_AMOUNT = 0.3
MIN_AREA = 0.15             # oriented area / rest area kept above this at every sample
MARGIN = 0.85               # vertices moved by more than this share of the largest motion: the lid margin
MARGIN_WEIGHT = 100.0
PENALTIES = (1e2, 1e3, 1e4, 1e5)


def _triangles(head):
    skin = np.zeros(len(head.points), bool)
    skin[head.regions["skin"]] = True
    return head.faces[skin[head.faces].all(axis=1)]


def _samples(head, name: str) -> list[list[tuple[float, np.ndarray]]]:
    """(blink weight, the other targets' offsets) of every pose the healed target must keep
    healthy, in two rounds: the closing path alone, then with the eye-look targets mixed in (the
    first round's answer starts the second: the mixed problem alone stalls in a poor minimum)."""
    side = name.removeprefix("eyeBlink")
    basis = head.basis().astype(np.float64)
    alone = [(w, np.zeros_like(basis[0])) for w in BLINK_WEIGHTS]
    mixed = [(w, CONTEXT_AMOUNT * basis[ARKIT_INDEX[f"eye{look}{side}"]]) for look in CONTEXTS for w in CONTEXT_WEIGHTS]
    return [alone, alone + mixed]


def heal(head, name: str, limit: float, min_area: float = MIN_AREA) -> np.ndarray:
    """The change [V, 3] of target ``name``'s offsets (zero off the vertices it moves)."""
    torch.set_num_threads(1)
    dt = torch.float64
    target = head.basis()[ARKIT_INDEX[name]].astype(np.float64)
    size = np.linalg.norm(target, axis=1)
    free = np.flatnonzero(size > 1e-7)
    faces = _triangles(head)
    faces = faces[np.isin(faces, free).any(axis=1)]
    edges = unique_edges(faces)
    rest = torch.tensor(head.points, dtype=dt)
    b = torch.tensor(target, dtype=dt)
    f = torch.tensor(faces)
    e = torch.tensor(edges)
    inv_len = 1.0 / (rest[e[:, 0]] - rest[e[:, 1]]).norm(dim=1)

    def geometry(p):
        a, u, v = p[f[:, 0]], p[f[:, 1]], p[f[:, 2]]
        return torch.linalg.cross(u - a, v - a), torch.stack([(u - a).norm(dim=1), (v - u).norm(dim=1), (a - v).norm(dim=1)], 1)

    n0, e0 = geometry(rest)
    area0 = (n0 * n0).sum(dim=1)
    anchor = torch.tensor(1.0 + MARGIN_WEIGHT * (size > MARGIN * size.max()), dtype=dt)[free]
    x = torch.zeros(len(free), 3, dtype=dt, requires_grad=True)
    ids = torch.tensor(free)
    scale = float(size.max()) ** 2

    def terms(x, samples):
        change = torch.zeros_like(b).index_put((ids,), x)
        fit = (inv_len[:, None] * (change[e[:, 0]] - change[e[:, 1]]) ** 2).sum() / inv_len.sum()
        fit = (fit + (anchor[:, None] * x ** 2).sum() / len(head.points)) / scale
        penalty = 0.0
        for w, other in samples:
            n, length = geometry(rest + w * (b + change) + other)
            ratio = length / e0
            penalty = penalty + (torch.relu(min_area - (n * n0).sum(dim=1) / area0) ** 2).sum() \
                + (torch.relu(ratio - limit) ** 2).sum() + 9.0 * (torch.relu(1.0 / limit - ratio) ** 2).sum()
        return fit, penalty

    for stage, poses in enumerate(_samples(head, name)):
        samples = [(w, torch.tensor(o, dtype=dt)) for w, o in poses]
        opt = torch.optim.LBFGS([x], lr=1, max_iter=500, history_size=20, line_search_fn="strong_wolfe",
                                tolerance_grad=1e-12, tolerance_change=1e-15)
        for mu in PENALTIES:
            def closure():
                opt.zero_grad()
                fit, penalty = terms(x, samples)
                loss = fit + mu * penalty
                loss.backward()
                return loss
            opt.step(closure)
            with torch.no_grad():
                fit, penalty = terms(x, samples)
            print(f"{name} round {stage + 1}: penalty weight {mu:g}: fit {float(fit):.3g}, penalty {float(penalty):.3g}")
    out = np.zeros_like(target)
    out[free] = x.detach().numpy()
    return out


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--limit", type=float, default=2.7, help="edge ratio kept within [1/limit, limit]")
    parser.add_argument("--min-area", type=float, default=MIN_AREA, help="oriented area kept above this share of the rest area")
    parser.add_argument("--out", default=str(HEALED_PATH))
    args = parser.parse_args()
    head = default_head()
    changes = np.stack([heal(head, name, args.limit, args.min_area) for name in HEALED_TARGETS])
    write_healed(args.out, head, changes, limit=args.limit)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
