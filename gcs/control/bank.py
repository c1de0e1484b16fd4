"""The schedule bank file written by ``gcs design --bank`` beside the gains file.

A bank holds gain schedules certified for sub-boxes of the fault box, each with its
certificate, for the active controller (:mod:`gcs.control.active`) to switch to when the
fault estimate is known well enough. Its first member is always the whole box: the gains
file itself, referenced by its digest (so a bank is refused beside gains it was not made
with), and the fallback the controller returns to. The switching certificate (the dwell
time, in samples, with what it was derived from) is the bank's too.

JSON, versioned, tied to the scenario's fingerprint like the gains file.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from gcs.control.faultstate import FaultBox
from gcs.control.gains import GainSchedule
from gcs.control.switching import same_model
from gcs.errors import UsageError, load_json_object, short_repr
from gcs.model.accommodated import Bounds, accommodated_box
from gcs.model.faultbox import NetGainBox
from gcs.model.scenario import BankSettings, Scenario

BANK_VERSION = 1


def schedule_digest(schedule: GainSchedule) -> str:
    """What identifies a schedule's law: its model and gains (not its timings)."""
    law = {
        k: getattr(schedule, k)
        for k in ("ad", "bd_nominal", "c_nominal", "gains", "estimator_gain", "sc_lag_samples")
    }
    return hashlib.sha256(json.dumps(law, sort_keys=True).encode()).hexdigest()[:16]


def bank_path_for(gains_path: str | Path) -> Path:
    """Where ``gcs design --bank`` writes the bank of ``gains.json``: ``gains.bank.json``."""
    p = Path(gains_path)
    return p.with_name(f"{p.stem}.bank.json")


def accommodated_net_box(scenario: Scenario, fallback: GainSchedule, box: FaultBox) -> NetGainBox:
    """The net gains the loop sees with the faults accommodated at estimates in ``box`` and
    the truth in ``box`` (:func:`gcs.model.accommodated.accommodated_box`), around the model
    gains of ``fallback`` (which every member of a bank shares)."""
    d = scenario.design
    plant = scenario.plant
    torque_gain, sensor_gain = fallback.model_gains(
        plant.discrete()[1], plant.c, plant.camera_output_index
    )
    return accommodated_box(
        box.theta_min,
        box.theta_max,
        box.omega_min,
        box.omega_max,
        scenario.faults.actuator_nonlinearity,
        scenario.faults.sensor_nonlinearity,
        Bounds(d.input_bound, d.output_bound_rad),
        torque_gain,
        sensor_gain,
    )


@dataclass(frozen=True)
class BankMember:
    """A schedule and the fault box it is certified for (with the accommodation on)."""

    box: FaultBox
    schedule: GainSchedule


@dataclass(frozen=True)
class ScheduleBank:
    """The whole-box schedule (member 0, the fallback) and the narrower ones."""

    scenario_name: str
    scenario_fingerprint: str
    members: tuple[BankMember, ...]
    #: Schedules change only at multiples of this many samples (see
    #: :mod:`gcs.verify.switching`); 0: not certified for switching (one member only).
    dwell_samples: int
    switching: dict[str, Any] = field(default_factory=dict)
    #: The scenario's ``[bank]`` settings it was designed with.
    settings: BankSettings = field(default_factory=BankSettings)
    version: int = BANK_VERSION

    @property
    def fallback(self) -> BankMember:
        return self.members[0]

    @classmethod
    def single(cls, schedule: GainSchedule, box: FaultBox) -> ScheduleBank:
        """A bank of the whole-box schedule only: accommodation without switching."""
        return cls(
            schedule.scenario_name,
            schedule.scenario_fingerprint,
            (BankMember(box, schedule),),
            0,
            {"note": "one schedule: nothing to switch"},
        )

    def to_json(self) -> str:
        fallback = self.fallback
        data = {
            "version": self.version,
            "scenario_name": self.scenario_name,
            "scenario_fingerprint": self.scenario_fingerprint,
            "fallback": {
                "digest": schedule_digest(fallback.schedule),
                "box": asdict(fallback.box),
            },
            "members": [
                {"box": asdict(m.box), "schedule": json.loads(m.schedule.to_json())}
                for m in self.members[1:]
            ],
            "dwell_samples": self.dwell_samples,
            "switching": self.switching,
            "settings": asdict(self.settings),
        }
        return json.dumps(data, indent=2)

    def save(self, path: str | Path) -> None:
        Path(path).write_text(self.to_json() + "\n")

    @classmethod
    def load(
        cls, path: str | Path, fallback: GainSchedule, settings: BankSettings | None = None
    ) -> ScheduleBank:
        """Read a bank made with the gains ``fallback`` (refused for any other gains) and,
        when given, the scenario's ``[bank]`` ``settings``."""
        p = str(path)
        bank = cls.from_dict(load_json_object(p), fallback, p)
        if settings is not None and bank.settings != settings:
            raise UsageError(
                f"{p}: settings: designed with other [bank] settings than the scenario's; "
                "run gcs design --bank again"
            )
        return bank

    @classmethod
    def from_dict(cls, data: dict[str, Any], fallback: GainSchedule, where: str) -> ScheduleBank:
        def fail(name: str, message: str) -> UsageError:
            return UsageError(f"{where}: {name}: {message}")

        if data.get("version") != BANK_VERSION:
            raise fail("version", f"expected {BANK_VERSION}, got {short_repr(data.get('version'))}")
        for name in ("scenario_name", "scenario_fingerprint", "fallback", "members"):
            if name not in data:
                raise fail(name, "missing field")
        if data["scenario_fingerprint"] != fallback.scenario_fingerprint:
            raise fail(
                "scenario_fingerprint",
                "made for another scenario than the gains; run gcs design --bank again",
            )
        head = data["fallback"]
        if not isinstance(head, dict) or head.get("digest") != schedule_digest(fallback):
            raise fail("fallback.digest", "made with other gains; run gcs design --bank again")
        members = [BankMember(_box(head.get("box"), "fallback.box", fail), fallback)]
        raw = data["members"]
        if not isinstance(raw, list):
            raise fail("members", "expected a list")
        for i, item in enumerate(raw):
            name = f"members[{i}]"
            if not isinstance(item, dict) or "schedule" not in item:
                raise fail(name, "expected an object with box and schedule")
            if not isinstance(item["schedule"], dict):
                raise fail(f"{name}.schedule", "expected an object")
            schedule = GainSchedule.from_dict(item["schedule"], f"{where}: {name}.schedule")
            why = same_model(fallback, schedule)
            if why is not None:
                raise fail(f"{name}.schedule", why)
            members.append(BankMember(_box(item.get("box"), f"{name}.box", fail), schedule))
        dwell = data.get("dwell_samples", 0)
        if isinstance(dwell, bool) or not isinstance(dwell, int) or dwell < 0:
            raise fail("dwell_samples", f"expected an integer >= 0, got {short_repr(dwell)}")
        if len(members) > 1 and dwell == 0:
            raise fail("dwell_samples", "a bank of several schedules needs its dwell time")
        switching = data.get("switching", {})
        if not isinstance(switching, dict):
            raise fail("switching", "expected an object")
        return cls(
            str(data["scenario_name"]),
            str(data["scenario_fingerprint"]),
            tuple(members),
            dwell,
            switching,
            _settings(data.get("settings", {}), fail),
        )


def _box(value: Any, name: str, fail: Any) -> FaultBox:
    if not isinstance(value, dict):
        raise fail(name, "expected an object")
    try:
        theta_min = tuple(float(v) for v in value["theta_min"])
        theta_max = tuple(float(v) for v in value["theta_max"])
        box = FaultBox(theta_min, theta_max, float(value["omega_min"]), float(value["omega_max"]))
    except KeyError as exc:
        raise fail(f"{name}.{exc.args[0]}", "missing field") from None
    except (TypeError, ValueError):
        raise fail(name, "expected numbers (theta_min, theta_max, omega_min, omega_max)") from None
    if len(theta_min) != len(theta_max) or not all(
        0.0 <= lo <= hi for lo, hi in zip(theta_min, theta_max, strict=True)
    ):
        raise fail(name, "theta_min and theta_max must pair up with 0 <= min <= max")
    if not 0.0 <= box.omega_min <= box.omega_max:
        raise fail(name, "must have 0 <= omega_min <= omega_max")
    return box


def _settings(value: Any, fail: Any) -> BankSettings:
    if not isinstance(value, dict) or set(value) - {"state_weights", "input_weights"}:
        raise fail("settings", "expected an object with state_weights and input_weights")

    def weights(name: str) -> tuple[float, ...] | None:
        raw = value.get(name)
        if raw is None:
            return None
        if not isinstance(raw, list) or not all(
            isinstance(v, int | float) and not isinstance(v, bool) for v in raw
        ):
            raise fail(f"settings.{name}", "expected a list of numbers or null")
        return tuple(float(v) for v in raw)

    return BankSettings(weights("state_weights"), weights("input_weights"))
