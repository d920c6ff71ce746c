"""DMDc fit time on 100k snapshots: pvreplay's Gram-matrix DMDc next to PyDMD's DMDc.

Both fit the same noisy 4-state / 6-input system in the same run, alternately; medians of
``--repeats`` fits. Also reports the relative difference of the two operators and the
time pvreplay takes to refuse an ill-posed data set (an input that is a copy of another).

    python benchmarks/bench_identify.py --json
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
import warnings

import numpy as np


def make_data(m: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    a = np.eye(4) + 0.01 * rng.standard_normal((4, 4))
    a /= max(1.0, np.abs(np.linalg.eigvals(a)).max() / 0.99)
    b = 0.1 * rng.standard_normal((4, 6))
    u = rng.standard_normal((m, 6))
    s = np.zeros((m, 4))
    for k in range(m - 1):
        s[k + 1] = a @ s[k] + b @ u[k]
    return s + 1e-4 * rng.standard_normal(s.shape), u


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true")
    parser.add_argument("--snapshots", type=int, default=100_000)
    parser.add_argument("--repeats", type=int, default=7)
    args = parser.parse_args()

    from pydmd import DMDc as PyDMDc

    from pvreplay.pipeline.identify import DMDc, IllPosedError

    s, u = make_data(args.snapshots)
    ours_t, peer_t = [], []
    ours = peer = None
    for _ in range(args.repeats):
        t0 = time.perf_counter()
        ours = DMDc().fit(s, u)
        ours_t.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            peer = PyDMDc(svd_rank=-1, svd_rank_omega=-1).fit(s.T, u[:-1].T)
        peer_t.append(time.perf_counter() - t0)
    assert ours is not None and peer is not None
    a_peer = (peer.basis @ peer.operator.as_numpy_array @ peer.basis.conj().T).real
    diff = float(np.linalg.norm(ours.A - a_peer) / np.linalg.norm(a_peer))

    bad_u = u.copy()
    bad_u[:, 1] = 2 * bad_u[:, 0]
    t0 = time.perf_counter()
    try:
        DMDc().fit(s, bad_u)
        refused = False
    except IllPosedError:
        refused = True
    refuse_ms = (time.perf_counter() - t0) * 1e3

    result = {
        "snapshots": args.snapshots,
        "pvreplay_ms": round(statistics.median(ours_t) * 1e3, 3),
        "pydmd_ms": round(statistics.median(peer_t) * 1e3, 3),
        "speedup": round(statistics.median(peer_t) / statistics.median(ours_t), 2),
        "a_rel_diff_vs_pydmd": diff,
        "ill_posed_refused": refused,
        "ill_posed_check_ms": round(refuse_ms, 3),
    }
    print(json.dumps(result) if args.json else "\n".join(f"{k}: {v}" for k, v in result.items()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
