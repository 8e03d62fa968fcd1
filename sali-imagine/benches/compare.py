"""Pairs the `JSON {...}` lines of alternating `model_sizes` (Rust) and `torch_peer.py` runs into ratio tables.

    python3 compare.py LOG...

Each LOG is the output of one run, in the order they ran; each Rust run is paired with the next torch run
(so a round "rust-dev, rust-release, torch" pairs both profiles with that torch run).
Prints, per Rust profile, a Markdown table of Rust / PyTorch ratios of the medians (best-of ratios in parentheses),
one column per round, against the goals of issue 14 (imagined node <= 0.8x, training step <= 1.5x).
Standard library only.
"""

import json
import sys

ROWS = [f"{m}.{k}" for k in ("forward", "step") for m in ("inpaint", "room", "spade", "discriminator", "waypoint")]
ROWS.append("node")
GOAL = {"node": 0.8, **{f"{m}.step": 1.5 for m in ("inpaint", "room", "spade", "discriminator", "waypoint")}}
LABEL = {"spade.step": "spade.step (G: G + D fwd, G bwd)", "node": "imagined node (no splatting)"}


def load(path):
    with open(path) as f:
        for line in f:
            if line.startswith("JSON "):
                return json.loads(line[5:])
    raise SystemExit(f"{path}: no JSON line")


def main(paths):
    runs = [load(p) for p in paths]
    variant = lambda t: t.get("omp_wait_policy", "default")  # noqa: E731
    pairs = []  # (rust, next torch run of each OMP_WAIT_POLICY)
    for i, r in enumerate(runs):
        if r["peer"] == "rust":
            seen = set()
            for t in runs[i + 1 :]:
                if t["peer"] == "torch" and variant(t) not in seen:
                    seen.add(variant(t))
                    pairs.append((r, t))
    for prof, var in sorted({(r["profile"], variant(t)) for r, t in pairs}):
        rounds = [(r, t) for r, t in pairs if r["profile"] == prof and variant(t) == var]
        rust = [r for r, _ in rounds]
        print(f"\n{prof} profile against torch (OMP_WAIT_POLICY {var}): Rust / PyTorch, medians (best-of), "
              f"{len(rounds)} rounds")
        head = " | ".join(f"round {i + 1}" for i in range(len(rounds)))
        print(f"| row | {head} | median of rounds | goal |")
        print("|---|" + "---:|" * (len(rounds) + 2))
        for row in ROWS:
            cells, meds = [], []
            for r, t in rounds:
                m = r[row]["median"] / t[row]["median"]
                b = r[row]["best"] / t[row]["best"]
                meds.append(m)
                cells.append(f"{m:.2f} ({b:.2f})")
            mid = sorted(meds)[len(meds) // 2]
            goal = GOAL.get(row)
            verdict = "" if goal is None else (f"≤ {goal} met" if mid <= goal else f"≤ {goal} **not met**")
            print(f"| {LABEL.get(row, row)} | " + " | ".join(cells) + f" | {mid:.2f} | {verdict} |")
        if "tree_node" in rust[0]:
            cells = [f"{r['tree_node']['median'] / t['node']['median']:.2f}" for r, t in rounds]
            print(f"| full tree per node (with splatting) / torch node | " + " | ".join(cells) + " | | |")
    print("\nabsolute medians, ms (per run, in order):")
    for r in runs:
        tag = f"torch-{variant(r)}" if r["peer"] == "torch" else f"rust-{r['profile']}"
        vals = " ".join(f"{row.split('.')[0][:5]}.{row.split('.')[-1][:1]}={r[row]['median']:.1f}" for row in ROWS)
        extra = f" tree={r['tree_node']['median']:.1f}" if "tree_node" in r else ""
        print(f"  {tag:<13} {vals}{extra}")


if __name__ == "__main__":
    main(sys.argv[1:])
