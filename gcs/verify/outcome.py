"""What a verification found: the exact mean-square test's result and the Monte Carlo's
rows per controller, as one JSON object or as a table."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from typing import Any

from gcs.units import number

#: Cases the table names where the exact test finds no mean-square stability (the JSON has
#: every one).
SHOWN_FAILING = 5


@dataclass(frozen=True)
class Verification:
    """The results of :func:`gcs.verify.campaign.exact_mss` (None: not run) and of
    :func:`gcs.verify.campaign.monte_carlo`."""

    mss: dict[str, Any] | None
    controllers: dict[str, Any]
    #: (runs finished, runs asked for) when the Monte Carlo was stopped before the end.
    stopped: tuple[int, int] | None = None
    #: Per other link of the certified set (perfect, iid, at_bound): its controllers' rows.
    link_cases: dict[str, Any] = field(default_factory=dict)

    def to_json(self) -> str:
        """One JSON object: ``controllers``, ``mss`` when the exact test ran, ``stopped``
        when the Monte Carlo did not finish."""
        data: dict[str, Any] = {} if self.mss is None else {"mss": self.mss}
        data["controllers"] = self.controllers
        if self.link_cases:
            data["link_cases"] = self.link_cases
        if self.stopped is not None:
            data["stopped"] = {"runs_done": self.stopped[0], "runs_total": self.stopped[1]}
        return json.dumps(data)

    def table_lines(self) -> list[str]:
        """The exact test's verdict (when it ran), then one row per controller."""
        lines = []
        if self.mss is not None:
            stable = self.mss["stable"]
            verdict = {True: "mean-square stable", False: "NOT mean-square stable"}.get(
                stable, "no verdict"
            )
            bounds = self.mss.get("upper_bounds", 0)
            of_which = (
                f" ({bounds} of them upper bounds: near 1, or no eigenvalue converged)"
                if bounds
                else ""
            )
            cases = f"{self.mss['cases']} cases"
            if self.mss.get("stopped"):
                cases = f"{self.mss['cases']} of {self.mss['cases_total']} cases (stopped)"
            radius = number(self.mss["radius_max"], ".4f", missing="-")
            lines.append(f"exact test: radius max {radius} over {cases}{of_which}: {verdict}")
            failing = self.mss.get("not_stable", [])
            for case in failing[:SHOWN_FAILING]:
                gains = ", ".join(f"{g:g}" for g in case["actuator_gain"])
                lines.append(
                    f"  radius {case['radius']:.4f} on C/A {case['ca_link']}, S/C arrival "
                    f"{case['sc_arrival']:g}, net gains actuator ({gains}) sensor "
                    f"{case['sensor_gain']:g}"
                )
            if len(failing) > SHOWN_FAILING:
                lines.append(f"  and {len(failing) - SHOWN_FAILING} more (--json lists them all)")
            bank = self.mss.get("bank")
            if bank is not None:
                held = "holds" if bank["holds"] else "does NOT hold"
                lines.append(
                    f"bank dwell {bank['dwell_samples']} samples: contraction at most "
                    f"{bank['gamma_max']:.4f} over {bank['loops']} loops on "
                    f"{len(bank['cases'])} chains (worst: {bank['worst']}): {held}"
                )
        lines.append(
            f"{'controller':<14}{'runs':>6}{'diverged':>10}{'rms (rad)':>12}{'max |u|':>10}"
            "  pointing error per step: mean / p95 over the runs"
        )
        for name, row in self.controllers.items():
            rms = number(row["rms"], ".4f", missing="-")
            mu = number(row["max_abs_input"], ".3f", missing="-")
            steps = "  ".join(_step_text(s) for s in row.get("pointing", []))
            lines.append(
                f"{name:<14}{row['runs']:>6}{row['diverged']:>10}{rms:>12}{mu:>10}  {steps}"
            )
        for case, rows in self.link_cases.items():
            for name, row in rows.items():
                rms = number(row["rms"], ".4f", missing="-")
                mu = number(row["max_abs_input"], ".3f", missing="-")
                steps = "  ".join(_step_text(s) for s in row.get("pointing", []))
                label = f"{name}@{case}"
                lines.append(
                    f"{label:<14}{row['runs']:>6}{row['diverged']:>10}{rms:>12}{mu:>10}  {steps}"
                )
        active = self.controllers.get("active", {}).get("faults")
        if active:
            for event in active["to_truth_s"]:
                parts = []
                for name, stats in event.items():
                    if not isinstance(stats, dict):
                        continue
                    median = number(stats["median_s"], ".2f", missing="never")
                    p95 = number(stats["p95_s"], ".2f", missing="never")
                    parts.append(f"{name} {median}/{p95} s")
                lines.append(
                    f"active: faults {event['kind']} at {event['at_s']:g} s, estimate within "
                    f"0.05 of the truth after (median/p95): " + ", ".join(parts)
                )
            lines.append(
                f"active: {active['switches']} schedule switches in "
                f"{active['runs_switching']} runs ({active['bank_members']} schedules)"
            )
        if self.stopped is not None:
            done, total = self.stopped
            lines.append(f"stopped: {done} of {total} runs finished; the rows count those only")
        return lines


def _step_text(step: dict[str, Any]) -> str:
    err = step.get("error_share")
    if not err:
        return f"@{step['at_s']:g}s -"
    return f"@{step['at_s']:g}s {100 * err['mean']:.1f}/{100 * err['p95']:.1f}%"
