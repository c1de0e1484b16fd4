"""``gcs design``: from a scenario to a certified gain schedule.

1. The net gain box the scenario asks for (:mod:`gcs.model.faultbox`) and the links it asks
   to certify (:mod:`gcs.model.linkset`: ``[design] links``, by default every delay chain
   within each link's bound and every arrival from the link's up to 1).
2. Synthesis LMI on the age rows of the scenario's centre completion (its exact age chain
   lumped to ages, :mod:`gcs.model.agechain`) over the actuator box vertices
   (:mod:`gcs.design.synthesis`); certificate LMI over every link of the set on its exact
   age chain, with a Lyapunov matrix per exact state (:mod:`gcs.design.robust`).
3. Estimator: steady-state Kalman gain for the centre sensor gain, with its Bernoulli LMI
   at both ends of the S/C arrival range.
4. Loop check: the full closed loop (estimator, commands by age, S/C losses) is mean-square
   stable at every vertex of the gain box, on the lumped chain of the centre completion.
5. If any step fails, bisect: first on the sectors' scale with the whole fault box, then,
   if even no sector fails, on the fault box's scale; report the largest set that passed.
6. Pattern check (:mod:`gcs.design.patterns`): the full loop on the link set's delay laws
   that reorder the most, without loss; where it fails, the gains are kept and the top of
   one actuator's fault range is lowered until it holds.

Steps 2 to 4 for one box are :func:`certify_box` and :func:`loop_check`, on the links and
chains of :func:`design_links`; the bank's members (:mod:`gcs.design.bank`) are certified
by the same functions.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from gcs.control.gains import CertifiedSet, GainSchedule, matrix_tuple
from gcs.design.jumpmodel import DesignModel
from gcs.design.patterns import first_failure, narrow_box, pattern_links, pattern_record
from gcs.design.robust import certify_links
from gcs.design.synthesis import (
    Weights,
    box_vertices,
    certify_estimator,
    kalman_gain,
    synthesize,
    unique_rows,
)
from gcs.model.agechain import AgeChain, PolytopeAgeChain, build_age_chain, build_polytope_chain
from gcs.model.faultbox import NetGainBox, requested_box
from gcs.model.linkset import LinkSet
from gcs.model.scenario import Scenario
from gcs.verify.loopcheck import check_vertices
from gcs.verify.vertices import VertexLink

N_AGES = 4
#: With one sensor the estimator waits this many samples beyond the S/C delay bound, so
#: that the echoes of applied commands (each carries the last six ages) are in: a wrong
#: guess of an applied command is what a single, nearly cancelling sensor cannot correct.
SINGLE_SENSOR_EXTRA_LAG = 2
MIN_SCALE = 1.0 / 64
BISECTION_STEPS = 5
#: Loop radius must stay below this (margin for the lumped-chain approximation).
LOOP_RADIUS_LIMIT = 0.998

Progress = Callable[[str], None]
SOLVER = "cvxpy/CLARABEL (synthesis), CLARABEL (certificate)"


@dataclass(frozen=True)
class Attempt:
    #: (fault box scale, sector scale)
    scale: tuple[float, float]
    passed: bool
    stage: str
    detail: str


@dataclass
class DesignReport:
    schedule: GainSchedule | None
    attempts: list[Attempt] = field(default_factory=list)
    requested: NetGainBox | None = None


def estimator_lag(scenario: Scenario) -> int:
    """Samples the estimator waits: the scenario's choice, else the S/C delay bound (plus
    ``SINGLE_SENSOR_EXTRA_LAG`` with a single sensor)."""
    if scenario.design.estimator_lag_samples is not None:
        return scenario.design.estimator_lag_samples
    extra = SINGLE_SENSOR_EXTRA_LAG if scenario.plant.n_outputs == 1 else 0
    return scenario.sc.settings.tau_max + extra


def design_weights(scenario: Scenario) -> Weights:
    """The scenario's guaranteed-cost weights, the synthesis defaults where it has none."""
    default = Weights()
    d = scenario.design
    return Weights(state=d.state_weights or default.state, input=d.input_weights or default.input)


def _age_rows(chains: list[AgeChain]) -> list[list[np.ndarray]]:
    aggregated = [c.aggregated() for c in chains]
    return [unique_rows([agg[i] for agg in aggregated]) for i in range(N_AGES + 1)]


@dataclass(frozen=True)
class DesignLinks:
    """The links a design certifies and the age chains its LMIs are written on, built once
    per scenario and shared by every box certified for it (the bisection's, the bank's)."""

    model: DesignModel
    sc: LinkSet
    ca: LinkSet
    #: the scenario's centre completion: its age rows for the synthesis, its lumped chain
    #: for the loop check
    center: AgeChain
    rows_center: list[list[np.ndarray]]
    #: every C/A link of the set, for the certificate
    polytope: PolytopeAgeChain
    #: the set's C/A delay patterns the loop is checked on (:mod:`gcs.design.patterns`)
    patterns: tuple[VertexLink, ...]

    def certified_set(self, scenario: Scenario, box: NetGainBox, note: str = "") -> CertifiedSet:
        """What a schedule that passed on ``box`` is certified for."""
        return CertifiedSet(
            box=box,
            input_bound=scenario.design.input_bound,
            output_bound_rad=scenario.design.output_bound_rad,
            ca_arrival=self.ca.arrival_min,
            sc_arrival=self.sc.arrival_min,
            ca_completions=self.ca.chains.n_vertices(),
            note=note,
            sc_chains=self.sc.chains.entries,
            ca_chains=self.ca.chains.entries,
        )


def design_links(scenario: Scenario) -> DesignLinks:
    """:class:`DesignLinks` of ``scenario`` (``[design] links``, :mod:`gcs.model.linkset`)."""
    ad, bd = scenario.plant.discrete()
    ca = scenario.ca.settings
    center = build_age_chain(ca.delay_modes.uniform_completion(), ca.arrival, N_AGES)
    ca_links = LinkSet.requested(scenario.ca, scenario.design.links)
    return DesignLinks(
        model=DesignModel(ad, bd, scenario.dt_s, N_AGES),
        sc=LinkSet.requested(scenario.sc, scenario.design.links),
        ca=ca_links,
        center=center,
        rows_center=_age_rows([center]),
        polytope=build_polytope_chain(ca_links.chains, ca_links.arrival_min, N_AGES),
        patterns=tuple(pattern_links(ca_links, N_AGES)),
    )


def estimator_gain(scenario: Scenario, c_hat: np.ndarray, box: NetGainBox) -> np.ndarray:
    """Steady-state Kalman gain for the model ``c_hat``."""
    ad, _ = scenario.plant.discrete()
    n_out = c_hat.shape[0]
    cam = scenario.plant.camera_output_index
    measurement = [1e-4] * n_out
    if n_out > 1:
        # Trust the camera channel less, the more uncertain its gain is.
        rel = (box.sensor_max - box.sensor_min) / max(1e-9, 2 * box.sensor_center)
        measurement[cam] = 1e-4 * (1.0 + 400.0 * rel**2)
    process = [1e-6, 1e-4, 1e-6, 1e-4]
    return kalman_gain(ad, c_hat, process, measurement)


@dataclass(frozen=True)
class BoxCertificate:
    """Gains that passed the synthesis, the certificate over the link set and the
    estimator's LMI on one box, and what each gave."""

    gains: tuple[np.ndarray, ...]
    estimator_gain: np.ndarray
    certified: CertifiedSet
    certificate: dict[str, Any]


@dataclass(frozen=True)
class BoxFailure:
    stage: str  #: "synthesis", "certificate" or "estimator"
    status: str


def certify_box(
    scenario: Scenario,
    links: DesignLinks,
    box: NetGainBox,
    c_hat: np.ndarray,
    weights: Weights,
    timings: dict[str, float],
    say: Progress,
    note: str = "",
) -> BoxCertificate | BoxFailure:
    """Steps 2 and 3 of the module docstring for the net gains ``box`` and the estimator's
    model ``c_hat``; solver times are added to ``timings``."""
    vertices = box_vertices(box.actuator_min, box.actuator_max)
    say("  synthesis LMI ...")
    syn = synthesize(links.model, links.rows_center, vertices, weights)
    timings["synthesis"] = timings.get("synthesis", 0.0) + syn.solve_time_s
    if syn.gains is None:
        say(f"  synthesis: {syn.status} ({syn.solve_time_s:.1f} s)")
        return BoxFailure("synthesis", syn.status)
    say(
        f"  synthesis: {syn.status}, {syn.n_lmis} LMIs up to {syn.max_lmi_size}x"
        f"{syn.max_lmi_size} ({syn.solve_time_s:.1f} s); certificate LMI ..."
    )
    cert = certify_links(links.model, syn.gains, links.polytope, vertices, weights)
    timings["certificate"] = timings.get("certificate", 0.0) + cert.solve_time_s
    if not cert.feasible:
        say(f"  certificate: {cert.status} ({cert.solve_time_s:.1f} s)")
        return BoxFailure("certificate", cert.status)
    l_gain = estimator_gain(scenario, c_hat, box)
    arrivals = (links.sc.arrival_min, 1.0)
    est = certify_estimator(links.model.ad, c_hat, l_gain, arrivals)
    if not est.feasible:
        return BoxFailure("estimator", est.status)
    return BoxCertificate(
        gains=tuple(syn.gains),
        estimator_gain=l_gain,
        certified=links.certified_set(scenario, box, note),
        certificate={
            "synthesis": {
                "status": syn.status,
                "lmis": syn.n_lmis,
                "max_lmi_size": syn.max_lmi_size,
                "cost_bound": syn.cost_bound,
            },
            "analysis": {
                "status": cert.status,
                "lmis": cert.n_lmis,
                "lyapunov_matrices": cert.n_matrices,
                "margin": cert.margin,
            },
            "estimator": {"status": est.status, "arrival": list(arrivals)},
        },
    )


def loop_check(
    schedule: GainSchedule, scenario: Scenario, links: DesignLinks, box: NetGainBox
) -> dict[str, Any]:
    """Step 4: the largest radius of the full linear loop at ``box``'s vertices on the
    centre completion's lumped chain (stops at the first past :data:`LOOP_RADIUS_LIMIT`)."""
    results = check_vertices(
        schedule, scenario, box, [links.center], aggregated=True, stop_above=LOOP_RADIUS_LIMIT
    )
    return {
        "radius_max": max(r.radius for r in results),
        "vertices": len(results),
        "chain": "lumped ages, centre completion",
    }


def design(
    scenario: Scenario, progress: Progress | None = None, weights: Weights | None = None
) -> DesignReport:
    say = progress or (lambda _msg: None)
    weights = weights or design_weights(scenario)
    started = time.perf_counter()
    timings: dict[str, float] = {}
    ad, bd = scenario.plant.discrete()
    report = DesignReport(schedule=None, requested=requested_box(scenario))

    t0 = time.perf_counter()
    links = design_links(scenario)
    timings["age_chains"] = time.perf_counter() - t0
    say(f"links to certify: S/C {links.sc.describe()}; C/A {links.ca.describe()}")
    say(
        f"age chains: the scenario's centre completion ({links.center.size} states) for the "
        f"synthesis; every C/A link of the set ({links.polytope.size} states, "
        f"{sum(len(r) for r in links.polytope.rows)} successor laws) for the certificate"
    )

    lag = estimator_lag(scenario)

    def attempt(fault_scale: float, sector_scale: float) -> GainSchedule | None:
        b = requested_box(scenario, fault_scale, sector_scale)
        scale = (fault_scale, sector_scale)
        say(
            f"fault box x{fault_scale:.3f}, sectors x{sector_scale:.3f}: actuator net gain in "
            f"{_fmt_box(b.actuator_min, b.actuator_max)}, camera sensor net gain in "
            f"[{b.sensor_min:.3f}, {b.sensor_max:.3f}]"
        )
        c_hat = scenario.plant.c.copy()
        c_hat[scenario.plant.camera_output_index] *= b.sensor_center
        got = certify_box(scenario, links, b, c_hat, weights, timings, say)
        if isinstance(got, BoxFailure):
            report.attempts.append(Attempt(scale, False, got.stage, got.status))
            return None
        theta_hat = np.array(b.actuator_center)
        schedule = GainSchedule(
            scenario_name=scenario.name,
            scenario_fingerprint=scenario.fingerprint,
            dt_s=scenario.dt_s,
            n_ages=N_AGES,
            sc_lag_samples=lag,
            ad=matrix_tuple(ad),
            bd_nominal=matrix_tuple(bd @ np.diag(theta_hat)),
            c_nominal=matrix_tuple(c_hat),
            gains=tuple(matrix_tuple(k) for k in got.gains),
            estimator_gain=matrix_tuple(got.estimator_gain),
            certified=got.certified,
            formulation=(
                "mode-dependent state feedback on the age-of-command Markov jump system "
                "(z = [x, u_prev, q], ages 0..3 + hold), guaranteed-cost LMI on the centre "
                "completion, polytopic over the net actuator gain box (sector of g by "
                "vertices); certificate: analysis LMI with a Lyapunov matrix per state of the "
                "exact age chain, at every vertex of the certified links' delay rows and "
                "arrival range and of the gain box; estimator: fixed-lag Kalman gain with a "
                "Bernoulli-arrival LMI at both ends of the S/C arrival range; loop: exact "
                "second-moment radius of the full linear loop at the box vertices"
            ),
            solver=SOLVER,
            certificate=got.certificate,
        )
        say("  loop check (full linear loop at the box vertices) ...")
        t1 = time.perf_counter()
        loop = loop_check(schedule, scenario, links, b)
        timings["loop_check"] = timings.get("loop_check", 0.0) + time.perf_counter() - t1
        worst = loop["radius_max"]
        if worst >= LOOP_RADIUS_LIMIT:
            report.attempts.append(Attempt(scale, False, "loop", f"radius {worst:.4f}"))
            say(f"  loop check: radius {worst:.4f} >= {LOOP_RADIUS_LIMIT} at a vertex")
            return None
        report.attempts.append(Attempt(scale, True, "all", f"loop radius {worst:.4f}"))
        say(f"  passed: loop radius at most {worst:.4f}")
        return _with(schedule, certificate={**schedule.certificate, "loop": loop})

    best = attempt(1.0, 1.0)
    if best is None:
        best = attempt(1.0, 0.0)
        if best is not None:
            best = _bisect(lambda s: attempt(1.0, s), best, 0.0, 1.0)
        else:
            best = attempt(MIN_SCALE, 0.0)
            if best is not None:
                best = _bisect(lambda s: attempt(s, 0.0), best, MIN_SCALE, 1.0)
    if best is not None:
        t2 = time.perf_counter()
        best = _screen_patterns(best, scenario, links, report, say)
        timings["pattern_check"] = time.perf_counter() - t2
    timings["total"] = time.perf_counter() - started
    if best is not None:
        best = _with(best, timings_s=dict(timings))
    report.schedule = best
    return report


def _screen_patterns(
    schedule: GainSchedule,
    scenario: Scenario,
    links: DesignLinks,
    report: DesignReport,
    say: Progress,
) -> GainSchedule | None:
    """Step 6: ``schedule`` with its box narrowed until the full loop holds on every delay
    pattern of :func:`gcs.design.patterns.pattern_links` (None: no narrowing of one
    actuator's range makes it hold)."""
    patterns = links.patterns
    if not patterns:
        return schedule
    box = schedule.certified.box
    scale = (box.fault_scale, box.sector_scale)
    say(f"pattern check: the full loop on {len(patterns)} delay patterns without loss ...")
    failed: list[VertexLink] = []
    narrowed: list[str] = []
    # Each round ends on a box where every pattern failed so far holds, so the next failure
    # is a new pattern: at most len(patterns) rounds narrow, and the one after passes.
    while True:
        failure, worst = first_failure(schedule, scenario, box, patterns, LOOP_RADIUS_LIMIT)
        if failure is None:
            break
        say(f"  {failure.describe()}")
        failed.append(failure.link)

        def passes(trial: NetGainBox) -> bool:
            # the newest failure first: the likeliest to fail again, and a failure stops it
            newest_first = failed[::-1]
            return (
                first_failure(schedule, scenario, trial, newest_first, LOOP_RADIUS_LIMIT)[0] is None
            )

        got = narrow_box(passes, box)
        if got is None:
            report.attempts.append(Attempt(scale, False, "patterns", failure.describe()))
            say("  no single actuator's fault range narrowed makes it hold")
            return None
        smaller, i = got
        top = smaller.actuator_max[i]
        line = (
            f"theta{i + 1} at most {smaller.theta_max[i]:.3f} (of {box.theta_max[i]:g}; net "
            f"actuator gain at most {top:.3f}): {failure.describe()}"
        )
        narrowed.append(line)
        say(f"  narrowed: {line}")
        box = smaller
    loop = dict(schedule.certificate.get("loop", {}))
    if narrowed:
        loop = loop_check(schedule, scenario, links, box)
        if loop["radius_max"] >= LOOP_RADIUS_LIMIT:
            detail = f"centre chain radius {loop['radius_max']:.4f} on the narrowed box"
            report.attempts.append(Attempt(scale, False, "patterns", detail))
            return None
        schedule = _with(schedule, certified=replace(schedule.certified, box=box))
    loop["patterns"] = pattern_record(patterns, worst, narrowed)
    say(f"  patterns: loop radius at most {worst:.4f}")
    return _with(schedule, certificate={**schedule.certificate, "loop": loop})


def _bisect(
    trial: Callable[[float], GainSchedule | None], best: GainSchedule, lo: float, hi: float
) -> GainSchedule:
    """Largest scale in ``(lo, hi)`` that passes, ``best`` being the schedule at ``lo``."""
    for _ in range(BISECTION_STEPS):
        mid = (lo + hi) / 2
        candidate = trial(mid)
        if candidate is None:
            hi = mid
        else:
            best, lo = candidate, mid
    return best


def _with(schedule: GainSchedule, **changes: object) -> GainSchedule:
    return replace(schedule, **changes)  # type: ignore[arg-type]


def _fmt_box(lo: tuple[float, ...], hi: tuple[float, ...]) -> str:
    return " x ".join(f"[{a:.3f}, {b:.3f}]" for a, b in zip(lo, hi, strict=True))


def nominal_schedule(
    scenario: Scenario,
    actuator_gain: tuple[float, ...] | None = None,
    sensor_gain: float = 1.0,
    lag: int | None = None,
    weights: Weights | None = None,
) -> GainSchedule:
    """A schedule without LMIs: the LQR of the design model in every age row.

    The model assumes the given net gains (default: healthy). Not certified; for baselines,
    for comparisons with the LMI design and for fast tests.
    """
    import scipy.linalg

    weights = weights or design_weights(scenario)
    ad, bd = scenario.plant.discrete()
    theta = np.ones(bd.shape[1]) if actuator_gain is None else np.array(actuator_gain)
    model = DesignModel(ad, bd, scenario.dt_s, N_AGES)
    a, b = model.a_mode(0, theta), model.b_mode(0, theta)
    q, r = np.diag(weights.state), np.diag(weights.input)
    p = scipy.linalg.solve_discrete_are(a, b, q, r)
    k = -np.linalg.solve(r + b.T @ p @ b, b.T @ p @ a)
    c_hat = scenario.plant.c.copy()
    c_hat[scenario.plant.camera_output_index] *= sensor_gain
    l_gain = kalman_gain(ad, c_hat, [1e-6, 1e-4, 1e-6, 1e-4], [1e-4] * c_hat.shape[0])
    if lag is None:
        lag = estimator_lag(scenario)
    net = tuple(float(v) for v in theta)
    point = NetGainBox(0.0, 0.0, net, net, sensor_gain, sensor_gain, (0.0, 0.0), (0.0, 0.0))
    certified = CertifiedSet(
        box=point,
        input_bound=None,
        output_bound_rad=None,
        ca_arrival=scenario.ca.settings.arrival,
        sc_arrival=scenario.sc.settings.arrival,
        ca_completions=0,
        note="nominal LQR, not certified",
    )
    return GainSchedule(
        scenario_name=scenario.name,
        scenario_fingerprint=scenario.fingerprint,
        dt_s=scenario.dt_s,
        n_ages=N_AGES,
        sc_lag_samples=lag,
        ad=matrix_tuple(ad),
        bd_nominal=matrix_tuple(bd @ np.diag(theta)),
        c_nominal=matrix_tuple(c_hat),
        gains=tuple(matrix_tuple(k) for _ in range(N_AGES)),
        estimator_gain=matrix_tuple(l_gain),
        certified=certified,
        formulation="nominal LQR in every age row (not certified)",
        solver="none",
    )
