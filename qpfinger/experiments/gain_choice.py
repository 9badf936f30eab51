"""Choose a controller's gains per finger from a sweep over recipe values (``recipe.*`` axes).

The rule (docs/controllers.md, "The paper's law at its best"), per finger, over the
finger's FEASIBLE episodes (targets inside the friction cone) of each recipe variant:

1. the most episodes that hold the contact as a success must: the direction phase reached,
   no contact loss, at most ``SLIP_DISTANCE_MM`` slid, the normal force within
   ``SUCCESS_FORCE_ERROR`` of its target (everything a success needs but the angle; the
   paper's own bound on K_theta: "high enough to allow for rotation around the contact point
   and low enough to prevent contact loss");
2. then the most successes (the suite's own criterion, the same for every formulation);
3. then the smallest median theta_meas_final [rad] (what the controller sees);
4. then the fewest y switches per second (median ``y_switch_rate_hz``), then the name.

``python -m qpfinger.experiments.gain_choice DIR [DIR ...]`` prints each finger's choice from
sweep folders' tables (their variants compete), with the recipe table of the gains it sets
(``[gains.<finger>]``, the swept ones).
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from qpfinger.experiments.metrics import SLIP_DISTANCE_MM, SUCCESS_FORCE_ERROR
from qpfinger.scenario.sweep import RECIPE_PREFIX


@dataclass(frozen=True)
class VariantScore:
    """One recipe variant's figures on one finger's feasible episodes.

    Attributes:
        formulation: the variant's name.
        finger: the finger.
        episodes: its feasible episodes.
        losses: contact losses over them.
        successes: how many succeeded.
        held: how many held the contact (rule 2).
        theta_meas_median: median theta_meas_final [rad] (inf when none reached the phase).
        y_switch_median: median y switches per second of the direction phase [Hz].
        values: the recipe axes' values (``recipe.<path>`` -> value).
    """

    formulation: str
    finger: str
    episodes: int
    losses: int
    successes: int
    held: int
    theta_meas_median: float
    y_switch_median: float
    values: dict[str, Any]

    def key(self) -> tuple[Any, ...]:
        """The sort key of the rule (the best first)."""
        return (
            -self.held,
            -self.successes,
            self.theta_meas_median,
            self.y_switch_median,
            self.formulation,
        )


def _median(xs: Sequence[float | None]) -> float:
    vals = sorted(x for x in xs if x is not None and math.isfinite(x))
    if not vals:
        return math.inf
    mid = len(vals) // 2
    return vals[mid] if len(vals) % 2 else 0.5 * (vals[mid - 1] + vals[mid])


def _isnan(x: Any) -> bool:
    return isinstance(x, float) and math.isnan(x)


def _held(row: dict[str, Any]) -> bool:
    slip = row.get("slip_distance_mm")
    err = row.get("normal_force_rel_error")
    return bool(
        row.get("reached_direction_phase")
        and not row.get("contact_losses")
        and slip is not None
        and slip <= SLIP_DISTANCE_MM
        and err is not None
        and err <= SUCCESS_FORCE_ERROR
    )


def score_variants(rows: Sequence[dict[str, Any]]) -> dict[str, list[VariantScore]]:
    """Every variant's score per finger, the best first (feasible, error-free rows only)."""
    groups: dict[tuple[str, str], list[dict[str, Any]]] = {}
    for r in rows:
        error = r.get("error")
        if r.get("feasible") in (None, False) or _isnan(r.get("feasible")):
            continue
        if isinstance(error, str) and error:
            continue
        groups.setdefault((str(r["finger"]), str(r["formulation"])), []).append(r)
    out: dict[str, list[VariantScore]] = {}
    for (finger, form), rs in groups.items():
        values = {k: v for k, v in rs[0].items() if k.startswith(RECIPE_PREFIX)}
        out.setdefault(finger, []).append(
            VariantScore(
                formulation=form,
                finger=finger,
                episodes=len(rs),
                losses=int(sum(int(r.get("contact_losses") or 0) for r in rs)),
                successes=sum(bool(r.get("success")) for r in rs),
                held=sum(_held(r) for r in rs),
                theta_meas_median=_median([r.get("theta_meas_final_rad") for r in rs]),
                y_switch_median=_median([r.get("y_switch_rate_hz") for r in rs]),
                values=values,
            )
        )
    return {f: sorted(v, key=VariantScore.key) for f, v in sorted(out.items())}


def gains_table(finger: str, score: VariantScore, table: str = "gains.default") -> str:
    """The recipe table that sets a variant's swept values for one finger: the axes under
    ``recipe.<table>.`` become keys of ``[gains.<finger>]``."""
    prefix = f"{RECIPE_PREFIX}{table}."
    lines = [f"[gains.{finger}]"]
    for k, v in score.values.items():
        if k.startswith(prefix):
            lines.append(f"{k[len(prefix) :]} = {v!r}")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    """Print each finger's best variants from a sweep folder (or table) and its gains."""
    from qpfinger.experiments.sweep_table import read_table

    parser = argparse.ArgumentParser(
        prog="python -m qpfinger.experiments.gain_choice",
        description="Choose per-finger gains from a sweep over recipe values.",
    )
    parser.add_argument(
        "tables", nargs="+", help="sweep folders, or their results.parquet / results.csv"
    )
    parser.add_argument("--top", type=int, default=3, help="variants shown per finger")
    args = parser.parse_args(argv)
    rows: list[dict[str, Any]] = []
    for table in args.tables:  # variants of several sweeps compete (their names differ)
        frame, _ = read_table(Path(table))
        rows += frame.to_dict("records")
    for finger, scores in score_variants(rows).items():
        print(f"{finger}:")
        for s in scores[: args.top]:
            print(
                f"  {s.formulation}: {s.losses} contact losses, {s.successes}/{s.episodes} "
                f"successes, {s.held} held, "
                f"median theta_meas_final {s.theta_meas_median:.3f} rad, "
                f"y {s.y_switch_median:.1f} switches/s"
            )
        print(gains_table(finger, scores[0]))
    return 0


if __name__ == "__main__":
    sys.exit(main())
