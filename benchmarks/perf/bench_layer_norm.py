"""What one hidden layer of the RLPD critic ensemble costs, piece by piece (issue 23): the batched matmul against
its per-member LayerNorm, forward and backward, one thread, CPU time.

    OMP_NUM_THREADS=1 PYTHONPATH=. .venv/bin/python benchmarks/perf/bench_layer_norm.py [--members 10 --batch 256]

Rows: the layer's ``baddbmm`` (N, B, 256) x (N, 256, 256) as `nets.EnsembleCritic` runs it; `F.layer_norm` without
an affine; the per-member gain and shift as the critic applies them (`addcmul` after `F.layer_norm`, since
`F.layer_norm`'s own affine is one for all members); the same with `mul` and `add`; and `F.group_norm` over the
members as groups, which takes a per-member affine in one kernel but needs the (B, N, H) layout. Each row is the
fastest of --rounds blocks of --reps calls of forward + ``backward`` of the sum.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable

import torch
import torch.nn.functional as F


def timed(f: Callable[[], None], reps: int, rounds: int) -> float:
    for _ in range(3):
        f()
    best = float("inf")
    for _ in range(rounds):
        t = time.process_time()
        for _ in range(reps):
            f()
        best = min(best, (time.process_time() - t) / reps * 1000.0)
    return best


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--members", type=int, default=10)
    ap.add_argument("--batch", type=int, default=256)
    ap.add_argument("--hidden", type=int, default=256)
    ap.add_argument("--reps", type=int, default=20)
    ap.add_argument("--rounds", type=int, default=5)
    args = ap.parse_args()
    torch.set_num_threads(1)
    n, b, h = args.members, args.batch, args.hidden
    x = torch.randn(n, b, h, requires_grad=True)
    w = torch.randn(n, h, h, requires_grad=True)
    bias = torch.randn(n, 1, h, requires_grad=True)
    g = torch.randn(n, 1, h, requires_grad=True)
    beta = torch.randn(n, 1, h, requires_grad=True)

    def grouped() -> torch.Tensor:
        flat = x.transpose(0, 1).reshape(b, n * h)
        return F.group_norm(flat, n, g.reshape(-1), beta.reshape(-1)).reshape(b, n, h).transpose(0, 1)

    cases: dict[str, Callable[[], torch.Tensor]] = {
        "matmul (baddbmm)": lambda: torch.baddbmm(bias, x, w.transpose(1, 2)),
        "layer_norm, no affine": lambda: F.layer_norm(x, (h,)),
        "layer_norm + addcmul (the critic's)": lambda: torch.addcmul(beta, F.layer_norm(x, (h,)), g),
        "layer_norm * g + beta": lambda: F.layer_norm(x, (h,)) * g + beta,
        "group_norm over members": grouped,
    }
    print(f"one hidden layer, {n} members, batch {b}, width {h}: forward + backward, ms (fastest of {args.rounds})")
    for name, f in cases.items():
        print(f"  {name:38s} {timed(lambda f=f: f().sum().backward(), args.reps, args.rounds):7.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
