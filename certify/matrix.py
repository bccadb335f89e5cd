"""``ap certify --matrix FILE.toml``: several allocators x boats x target speeds x seeds in one run.

Every (boat, target speed, seed) cell builds one plan (run-keyed draws: :mod:`certify.scenarios`)
and certifies every allocator on that same plan. The combined table has one row per (boat, target
speed, allocator): the score's mean and sample standard deviation over the seeds, the reliability
runs pooled over the seeds with their 95 % Wilson interval, and the capability rows finished. The
matrix file:

    allocators = ["pid", "damped"]        # registry names or policy paths
    seeds = [0, 1, 2]
    boats = ["vessel/boats/test_boat.toml"]   # optional, relative to the file; default the shipped boat
    target_speeds_kn = [20.0, 30.0]       # optional, kn; default each boat's top speed
    runs = 200                            # optional: reliability runs per cell (default certify.toml)

With two or more allocators the matrix also pairs them (:func:`paired`): the random tracks of a
(boat, target speed, seed) are the same tracks for every allocator, so each track is a matched
pair of outcomes, and McNemar's exact test on the discordant pairs (one allocator finished, the
other not) asks whether the two differ in reliability. ``ap certify --compare A,B[,C] --seeds N``
is this matrix of the named allocators over the seeds S..S+N-1 (S = ``--seed``).
"""

from __future__ import annotations

import math
import statistics
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from taichi_ocean.config import load_toml, require

MATRIX_JSON = "matrix.json"
MATRIX_MD = "matrix.md"


@dataclass(frozen=True)
class MatrixConfig:
    """What ``--matrix`` reads (module doc)."""

    allocators: tuple[str, ...]
    """Allocator names or policy paths, at least one."""
    seeds: tuple[int, ...]
    """Certification seeds, at least one."""
    boats: tuple[str, ...] = ()
    """Boat TOML files, relative to the matrix file; empty: the shipped boat."""
    target_speeds_kn: tuple[float, ...] = ()
    """v_target, kn; empty: each boat's top speed."""
    runs: int | None = None
    """Reliability runs per cell, count; None: certify.toml's."""

    def __post_init__(self) -> None:
        require(len(self.allocators) >= 1, "allocators must name at least one allocator")
        require(len(self.seeds) >= 1, "seeds must hold at least one seed")
        require(len(set(self.seeds)) == len(self.seeds), f"seeds repeat: {self.seeds}")
        require(
            all(math.isfinite(v) and v > 0 for v in self.target_speeds_kn),
            f"target_speeds_kn must be > 0 kn, got {self.target_speeds_kn}",
        )
        require(self.runs is None or self.runs >= 1, f"runs must be >= 1, got {self.runs}")


def load_matrix(path: str | Path) -> MatrixConfig:
    """Load a matrix file; boat paths are made relative to its directory.

    Raises:
        taichi_ocean.config.ConfigError: naming the file and the field.
    """
    import dataclasses

    path = Path(path)
    matrix = load_toml(MatrixConfig, path)
    boats = tuple(str((path.parent / b).resolve()) for b in matrix.boats)
    return dataclasses.replace(matrix, boats=boats)


def summarise(cells: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """One row per (boat, target speed, allocator) over its seeds (module doc)."""
    from certify.score import tier
    from certify.stats import wilson_interval

    groups: dict[tuple, list[dict[str, Any]]] = {}
    for cell in cells:
        groups.setdefault((cell["boat"], cell["target_speed_kn"], cell["allocator"]), []).append(
            cell
        )
    rows = []
    for (boat, speed, allocator), group in groups.items():
        scores = [c["report"]["score"] for c in group]
        rel = [c["report"]["reliability"] for c in group]
        finished, runs = sum(r["finished"] for r in rel), sum(r["runs"] for r in rel)
        low, high = wilson_interval(finished, runs)
        caps = [row for c in group for row in c["report"]["capability_loss"]]
        rows.append(
            {
                "boat": boat,
                "target_speed_kn": speed,
                "allocator": allocator,
                "seeds": [c["seed"] for c in group],
                "score_mean": statistics.fmean(scores),
                "score_std": statistics.stdev(scores) if len(scores) > 1 else 0.0,
                "tier_of_mean": tier(statistics.fmean(scores)),
                "reliability_finished": finished,
                "reliability_runs": runs,
                "success_rate": finished / runs,
                "ci95": [low, high],
                "capability_rows_finished": sum(1 for r in caps if r["finished"]),
                "capability_rows": len(caps),
                "capability": _capability(caps),
            }
        )
    return rows


def mcnemar_exact(a_only: int, b_only: int) -> float:
    """Two-sided p-value of McNemar's exact test on the discordant pairs: ``a_only`` tracks that
    only A finished and ``b_only`` that only B did (counts). Under the null hypothesis of equal
    reliability each discordant pair goes either way with probability 1/2, so ``a_only`` is
    binomial(a_only + b_only, 1/2) (scipy's exact binomial test); 1 when no pair is discordant."""
    from scipy.stats import binomtest

    if a_only < 0 or b_only < 0:
        raise ValueError(f"discordant counts must be >= 0, got {a_only} and {b_only}")
    discordant = a_only + b_only
    return 1.0 if discordant == 0 else float(binomtest(a_only, discordant, 0.5).pvalue)


def paired(cells: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Every pair (A, B) of allocators, A listed before B, per (boat, target speed), over the seeds
    they share: the random tracks' outcomes pooled over those seeds as a 2 x 2 table of matched
    pairs (``both``, ``a_only``, ``b_only``, ``neither`` finished), McNemar's exact p
    (:func:`mcnemar_exact`), and the score of each seed with the mean difference A - B.

    Each cell needs ``finished_runs``: the outcome of every random track of its plan, in plan
    order (the same order for every allocator of that plan)."""
    import numpy as np

    by_key: dict[tuple, dict[str, dict[int, dict[str, Any]]]] = {}
    for cell in cells:
        key = (cell["boat"], cell["target_speed_kn"])
        by_key.setdefault(key, {}).setdefault(cell["allocator"], {})[cell["seed"]] = cell
    rows = []
    for (boat, speed), allocators in by_key.items():
        names = list(allocators)
        for i, a in enumerate(names):
            for b in names[i + 1 :]:
                seeds = [s for s in allocators[a] if s in allocators[b]]
                fin_a = np.concatenate([allocators[a][s]["finished_runs"] for s in seeds])
                fin_b = np.concatenate([allocators[b][s]["finished_runs"] for s in seeds])
                if fin_a.shape != fin_b.shape:
                    raise ValueError(f"{a} and {b} ran different plans: no pairs to compare")
                a_only = int((fin_a & ~fin_b).sum())
                b_only = int((fin_b & ~fin_a).sum())
                score_a = [allocators[a][s]["report"]["score"] for s in seeds]
                score_b = [allocators[b][s]["report"]["score"] for s in seeds]
                rows.append(
                    {
                        "boat": boat,
                        "target_speed_kn": speed,
                        "a": a,
                        "b": b,
                        "seeds": seeds,
                        "runs": int(fin_a.size),
                        "both": int((fin_a & fin_b).sum()),
                        "a_only": a_only,
                        "b_only": b_only,
                        "neither": int((~fin_a & ~fin_b).sum()),
                        "mcnemar_p": mcnemar_exact(a_only, b_only),
                        "score_a": score_a,
                        "score_b": score_b,
                        "score_difference_mean": statistics.fmean(
                            x - y for x, y in zip(score_a, score_b)
                        ),
                        "seeds_a_scores_higher": sum(x > y for x, y in zip(score_a, score_b)),
                    }
                )
    return rows


def format_paired(rows: list[dict[str, Any]]) -> str:
    """The pairs of :func:`paired` as Markdown ("" without pairs)."""
    if not rows:
        return ""
    lines = [
        "## Paired comparison",
        "",
        "Random tracks of the same seed are the same tracks for every allocator. Reliability: "
        "matched pairs pooled over the seeds (both finished / only A / only B / neither) and "
        "McNemar's exact two-sided p on the discordant pairs. Score: each seed's A and B (eq. "
        "5.1), the mean difference A - B, and the seeds where A scores higher.",
        "",
        "| Boat | kn | A | B | Tracks | Both | Only A | Only B | Neither | McNemar p | Scores A | "
        "Scores B | A - B (mean) | A higher |",
        "|" + "---|" * 14,
    ]
    for r in rows:
        cells = [
            Path(r["boat"]).stem,
            f"{r['target_speed_kn']:.1f}",
            f"`{r['a']}`",
            f"`{r['b']}`",
            str(r["runs"]),
            str(r["both"]),
            str(r["a_only"]),
            str(r["b_only"]),
            str(r["neither"]),
            f"{r['mcnemar_p']:.3g}",
            ", ".join(f"{v:.2f}" for v in r["score_a"]),
            ", ".join(f"{v:.2f}" for v in r["score_b"]),
            f"{r['score_difference_mean']:+.2f}",
            f"{r['seeds_a_scores_higher']}/{len(r['seeds'])}",
        ]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _capability(rows: list[dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """Per loss case over every seed and track: rows finished, worst max |CTE|, mean velocity %."""
    out: dict[str, dict[str, Any]] = {}
    for case in sorted({r["case"] for r in rows}):
        mine = [r for r in rows if r["case"] == case]
        out[case] = {
            "rows_finished": sum(1 for r in mine if r["finished"]),
            "rows": len(mine),
            "cte_max_m": max(r["cte_max_m"] for r in mine),
            "velocity_pct": statistics.fmean(r["velocity_pct"] for r in mine),
        }
    return out


def format_matrix(rows: list[dict[str, Any]]) -> str:
    """The combined table as Markdown (also what the terminal shows)."""
    cases = sorted({case for r in rows for case in r["capability"]})
    head = ["Boat", "kn", "Allocator", "Seeds", "Score", "Reliability (95 % Wilson)", "Cap. rows"]
    lines = [
        "# Certification matrix",
        "",
        "Score: mean ± sample standard deviation over the seeds (eq. 5.1, sec. 5.4). Reliability: "
        "random tracks finished, pooled over the seeds. Capability: rows finished, worst max "
        "|CTE| (m) per loss case.",
        "",
        "| " + " | ".join(head + cases) + " |",
        "|" + "---|" * (len(head) + len(cases)),
    ]
    for r in rows:
        lo, hi = r["ci95"]
        cells = [
            Path(r["boat"]).stem,
            f"{r['target_speed_kn']:.1f}",
            f"`{r['allocator']}`",
            str(len(r["seeds"])),
            f"{r['score_mean']:.2f} ± {r['score_std']:.2f} (tier {r['tier_of_mean']})",
            f"{r['reliability_finished']}/{r['reliability_runs']}, "
            f"{100 * r['success_rate']:.2f} % ({100 * lo:.2f}-{100 * hi:.2f} %)",
            f"{r['capability_rows_finished']}/{r['capability_rows']}",
        ]
        cells += [
            f"{r['capability'][c]['rows_finished']}/{r['capability'][c]['rows']}, "
            f"{r['capability'][c]['cte_max_m']:.2f}"
            if c in r["capability"]
            else "-"
            for c in cases
        ]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"
