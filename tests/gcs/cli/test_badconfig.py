"""Bad configuration: every invalid scenario or gains file, given to any command that reads
it, is one line on stderr naming the file and the field, exit status 2, never a traceback.

Hypothesis mutates the valid ``scenarios/device.toml`` (wrong types, missing keys, negative
or non-finite numbers, probabilities out of range or rows that do not sum, unknown keys,
wrong-shaped matrices, malformed TOML, empty files, binary garbage) and a valid gain schedule
for it (truncated JSON, wrong shapes, NaN gains, missing fields, another scenario's gains).
Each mutation is invalid by construction and is first checked in-process to be refused (so
a gap in validation fails here rather than starting a run); then ``gcs design``, ``gcs
verify``, ``gcs run``, ``sim-vehicle`` and ``sim-link`` run in-process on the file.
"""

from __future__ import annotations

import copy
import io
import json
import math
import re
import tomllib
from collections.abc import Callable, Iterator, Sequence
from contextlib import redirect_stderr, redirect_stdout
from pathlib import Path
from typing import Any

import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from gcs.cli.main import main as gcs_main
from gcs.control.gains import GainSchedule
from gcs.errors import UsageError
from gcs.model.scenario import ScenarioError, load_scenario
from sim_vehicle.cli import link_main, vehicle_main
from tests.helpers import PROJECT_ROOT

ROOT = PROJECT_ROOT
DEVICE = ROOT / "scenarios" / "device.toml"
DEVICE_TEXT = DEVICE.read_text()
DEVICE_DATA: dict[str, Any] = tomllib.loads(DEVICE_TEXT)

#: Derandomized and small: the same examples every run, a few seconds in all.
BAD = settings(
    derandomize=True,
    database=None,
    max_examples=25,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much],
)

Path_ = tuple[str | int, ...]


# --------------------------------------------------------------------------- TOML writer


def toml_value(value: Any) -> str:
    """One value as inline TOML (tables inline, strings JSON-escaped)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return repr(value)
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, list):
        return "[" + ", ".join(toml_value(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{json.dumps(k)} = {toml_value(v)}" for k, v in value.items()) + "}"
    raise TypeError(f"no TOML for {value!r}")


def to_toml(data: dict[str, Any]) -> str:
    return "".join(f"{json.dumps(k)} = {toml_value(v)}\n" for k, v in data.items())


# --------------------------------------------------------------------------- paths


def nodes(data: Any, path: Path_ = ()) -> Iterator[tuple[Path_, Any]]:
    """Every value of a parsed document with its path (containers before their items)."""
    if path:
        yield path, data
    if isinstance(data, dict):
        for k, v in data.items():
            yield from nodes(v, (*path, k))
    elif isinstance(data, list):
        for i, v in enumerate(data):
            yield from nodes(v, (*path, i))


def field_name(path: Path_) -> str:
    """The dotted name the error must show: the path up to its last key, indices of
    arrays of tables as ``[i]`` (``reference.steps[0].at_s``, ``plant.a`` for an entry)."""
    last = max(i for i, p in enumerate(path) if isinstance(p, str))
    out = ""
    for p in path[: last + 1]:
        out += f"[{p}]" if isinstance(p, int) else (f".{p}" if out else p)
    return out


def get(data: Any, path: Path_) -> Any:
    for p in path:
        data = data[p]
    return data


def put(data: Any, path: Path_, value: Any) -> None:
    get(data, path[:-1])[path[-1]] = value


def is_number(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool)


def in_delay_modes(path: Path_) -> bool:
    return "delay_modes" in path


#: Numeric leaves that may be negative (plant matrices, reference values, nonlinearity gain).
SIGNED = ("a", "b", "value_rad", "gain")
#: Numeric leaves that are probabilities or effectiveness factors (at most 1).
AT_MOST_ONE = (
    "arrival",
    "delay_modes",
    "theta",
    "omega",
    "theta_min",
    "theta_max",
    "omega_min",
    "omega_max",
    "loss_margin",
)

ALL = list(nodes(DEVICE_DATA))
NUMERIC = [p for p, v in ALL if is_number(v)]
NON_NEGATIVE = [p for p in NUMERIC if not any(s in p for s in SIGNED)]
PROBABILITY = [p for p in NUMERIC if any(s in p for s in AT_MOST_ONE)]
TABLES = [()] + [p for p, v in ALL if isinstance(v, dict)]
REQUIRED: list[Path_] = [
    ("plant",),
    ("plant", "a"),
    ("plant", "b"),
    ("plant", "dt_s"),
    ("links",),
    ("links", "sc"),
    ("links", "ca"),
    ("links", "sc", "arrival"),
    ("links", "ca", "arrival"),
    ("links", "sc", "delay_modes"),
    ("links", "ca", "delay_modes"),
    ("reference", "steps", 0, "at_s"),
    ("reference", "steps", 1, "value_rad"),
    ("reference", "sine", "amplitude_rad"),
    ("reference", "sine", "frequency_hz"),
]
MATRICES: list[Path_] = [
    ("plant", "a"),
    ("plant", "b"),
    ("links", "sc", "delay_modes"),
    ("links", "ca", "delay_modes"),
]
VECTORS: list[Path_] = [
    ("faults", "theta"),
    ("design", "theta_min"),
    ("design", "theta_max"),
    ("vehicle", "input_full_scale"),
]


def other_kind(value: Any) -> st.SearchStrategy[Any]:
    """Values of a different kind than ``value`` (never a valid stand-in for it)."""
    if isinstance(value, str):
        return st.sampled_from([1.5, True, [1.0], {"x": 1.0}])
    if is_number(value):
        return st.sampled_from(["text", True, False, {"x": 1.0}, [1.0, 2.0]])
    if isinstance(value, list):
        return st.sampled_from(["text", 0.5, True, {"x": 1.0}])
    return st.sampled_from(["text", 0.5, True, [1.0, 2.0]])


# --------------------------------------------------------------------------- mutations
# Each strategy gives (description, file bytes, field the error must name or None).

Mutation = tuple[str, bytes, str | None]


def _doc(data: dict[str, Any]) -> bytes:
    return to_toml(data).encode()


@st.composite
def non_finite(draw: st.DrawFn) -> Mutation:
    data = copy.deepcopy(DEVICE_DATA)
    path = draw(st.sampled_from(NUMERIC))
    value = draw(st.sampled_from([math.nan, math.inf, -math.inf, 10**400]))
    put(data, path, value)
    return f"{path} = {value!r}"[:80], _doc(data), field_name(path)


@st.composite
def wrong_type(draw: st.DrawFn) -> Mutation:
    data = copy.deepcopy(DEVICE_DATA)
    path, old = draw(st.sampled_from(ALL))
    if old == "?":  # an unknown matrix entry: any other string is wrong
        value: Any = draw(st.sampled_from(["unknown", True, {"x": 1.0}, [0.1]]))
    else:
        value = draw(other_kind(old))
    put(data, path, value)
    return f"{path} = {value!r}", _doc(data), field_name(path)


@st.composite
def missing(draw: st.DrawFn) -> Mutation:
    data = copy.deepcopy(DEVICE_DATA)
    path = draw(st.sampled_from(REQUIRED))
    del get(data, path[:-1])[path[-1]]
    return f"del {path}", _doc(data), field_name(path)


@st.composite
def negative(draw: st.DrawFn) -> Mutation:
    data = copy.deepcopy(DEVICE_DATA)
    path = draw(st.sampled_from(NON_NEGATIVE))
    value = -draw(st.floats(1e-3, 1e6))
    put(data, path, value)
    return f"{path} = {value!r}", _doc(data), field_name(path)


@st.composite
def above_one(draw: st.DrawFn) -> Mutation:
    data = copy.deepcopy(DEVICE_DATA)
    path = draw(st.sampled_from(PROBABILITY))
    value = draw(st.floats(1.001, 10.0))
    put(data, path, value)
    return f"{path} = {value!r}", _doc(data), field_name(path)


@st.composite
def bad_row(draw: st.DrawFn) -> Mutation:
    """A transition row whose known entries sum past 1, or with no unknown entry and a sum
    other than 1."""
    data = copy.deepcopy(DEVICE_DATA)
    link = draw(st.sampled_from(["sc", "ca"]))
    rows = data["links"][link]["delay_modes"]
    i = draw(st.integers(0, len(rows) - 1))
    row = rows[i]
    known = [j for j, v in enumerate(row) if v != "?"]
    j = draw(st.sampled_from(known))
    if draw(st.booleans()):
        others = sum(v for k, v in enumerate(row) if k != j and v != "?")
        row[j] = 1.0 - others + draw(st.floats(0.01, 0.5))
        what = "sum past 1"
    else:
        rows[i] = [0.0 if v == "?" else v for v in row]
        rows[i][j] = row[j] / 2
        what = "no unknown, sum below 1"
    return f"links.{link}.delay_modes row {i + 1}: {what}", _doc(data), f"links.{link}.delay_modes"


@st.composite
def unknown_key(draw: st.DrawFn) -> Mutation:
    data = copy.deepcopy(DEVICE_DATA)
    path = draw(st.sampled_from(TABLES))
    key = "x_" + draw(st.text("abcdefghijklmnopqrstuvwxyz_0123456789", min_size=1, max_size=8))
    get(data, path)[key] = draw(st.sampled_from([1.0, "on", [1, 2], {"k": 1}]))
    return f"{path} + {key}", _doc(data), field_name((*path, key))


@st.composite
def wrong_shape(draw: st.DrawFn) -> Mutation:
    data = copy.deepcopy(DEVICE_DATA)
    if draw(st.booleans()):
        path = draw(st.sampled_from(MATRICES))
        m = get(data, path)
        how = draw(
            st.sampled_from(
                [
                    "drop row",
                    "drop column",
                    "ragged",
                    "extra row",
                    "extra column",
                    "empty",
                    "empty rows",
                    "flat",
                ]
            )
        )
        if how == "drop row":
            m.pop(draw(st.integers(0, len(m) - 1)))
        elif how == "drop column":
            for row in m:
                row.pop()
        elif how == "ragged":
            m[draw(st.integers(0, len(m) - 1))].pop()
        elif how == "extra row":
            m.append(list(m[0]))
        elif how == "extra column":
            for row in m:
                row.append(0.0)
        elif how == "empty":
            put(data, path, [])
        elif how == "empty rows":
            put(data, path, [[] for _ in m])
        else:
            put(data, path, [v for row in m for v in row])
    else:
        path = draw(st.sampled_from(VECTORS))
        v = get(data, path)
        how = draw(st.sampled_from(["short", "long", "nested"]))
        put(data, path, v[:-1] if how == "short" else [*v, 1.0] if how == "long" else [v])
    return f"{path}: {how}", _doc(data), field_name(path)


#: Invalid additions to the link tables (timelines, blackouts, bursts), with the field.
BAD_EXTRAS: list[tuple[str, Any, str]] = [
    (
        "timeline",
        [{"at_s": 3.0, "arrival": 0.5}, {"at_s": 1.0, "arrival": 0.6}],
        "timeline[1].at_s",
    ),
    (
        "timeline",
        [{"at_s": 1.0, "delay_modes": [[1.0, 0.0], [0.0, 1.0]]}],
        "timeline[0].delay_modes",
    ),
    ("timeline", [{"arrival": 0.5}], "timeline[0].at_s"),
    ("timeline", [{"at_s": 1.0, "arrival": 1.5}], "timeline[0].arrival"),
    ("timeline", {"at_s": 1.0}, "timeline"),
    ("blackouts", [{"start_s": 1.0, "duration_s": 0.0}], "blackouts[0].duration_s"),
    ("blackouts", [{"start_s": 1.0}], "blackouts[0].duration_s"),
    ("bursts", {"p_good_to_bad": 1.5, "p_bad_to_good": 0.1}, "bursts.p_good_to_bad"),
    ("bursts", {"p_good_to_bad": 0.1}, "bursts.p_bad_to_good"),
    (
        "bursts",
        {"p_good_to_bad": 0.1, "p_bad_to_good": 0.1, "loss_bad": math.nan},
        "bursts.loss_bad",
    ),
    ("duplicate_probability", -0.1, "duplicate_probability"),
    ("initial_mode", 4, "initial_mode"),
    ("initial_mode", 1.5, "initial_mode"),
]


@st.composite
def bad_extra(draw: st.DrawFn) -> Mutation:
    data = copy.deepcopy(DEVICE_DATA)
    link = draw(st.sampled_from(["sc", "ca"]))
    key, value, name = draw(st.sampled_from(BAD_EXTRAS))
    data["links"][link][key] = copy.deepcopy(value)
    return f"links.{link}.{key} = {value!r}", _doc(data), f"links.{link}.{name}"


#: Values of the right type that are still unusable, with the field they are at.
ODD_VALUES: list[tuple[Path_, Any]] = [
    (("name",), ""),
    (("name",), "../elsewhere"),
    (("name",), "two\nlines"),
    (("plant", "a", 1, 0), 1e6),
    (("plant", "b", 3, 1), -1e6),
    (("links", "sc", "delay_modes"), ["?"]),
    (("links", "ca", "delay_modes"), [[]]),
    (("design", "theta_min"), [1.0, 1.5]),
    (("design", "omega_max"), 0.4),
    (("design", "estimator_lag_samples"), 2.5),
    (("design", "estimator_lag_samples"), 51),
    (("reference", "steps"), [{"at_s": 1.0, "value_rad": 3.0}]),
    (("reference", "sine", "frequency_hz"), 11.0),
    (("plant", "sensors"), "lidar"),
    (("faults", "actuator_nonlinearity", "kind"), "cubic"),
    (("faults", "omega"), [0.5, 0.5]),
    (("faults", "timeline"), [{"at_s": 1.0, "theta": 2}]),
]


@st.composite
def odd_value(draw: st.DrawFn) -> Mutation:
    data = copy.deepcopy(DEVICE_DATA)
    path, value = draw(st.sampled_from(ODD_VALUES))
    put(data, path, copy.deepcopy(value))
    # omega_max below omega_min is named at omega_min (the bound that exceeds the other)
    name = "design.omega_min" if path[-1] == "omega_max" else field_name(path)
    return f"{path} = {value!r}", _doc(data), name


@st.composite
def malformed(draw: st.DrawFn) -> Mutation:
    """Text-level damage: a cut, or a stray piece of TOML syntax."""
    text = DEVICE_TEXT
    if draw(st.booleans()):
        cut = draw(st.integers(0, len(text) - 1))
        return f"cut at {cut}", text[:cut].encode(), None
    at = draw(st.integers(0, len(text)))
    piece = draw(
        st.sampled_from(
            [
                "[",
                "]",
                "[[",
                "{",
                "}",
                "=",
                "= =",
                '"',
                ",",
                "\\",
                "\x00",
                "\x7f",
                "[plant]\n",
                "a = 1\na = 2\n",
            ]
        )
    )
    return f"{piece!r} at {at}", (text[:at] + piece + text[at:]).encode(), None


SCENARIO_MUTATIONS: dict[str, st.SearchStrategy[Mutation]] = {
    "non-finite number": non_finite(),
    "wrong type": wrong_type(),
    "missing required key": missing(),
    "negative number": negative(),
    "probability above 1": above_one(),
    "transition row": bad_row(),
    "unknown key": unknown_key(),
    "wrong shape": wrong_shape(),
    "bad timeline, blackout or bursts": bad_extra(),
    "odd value": odd_value(),
    "malformed TOML": malformed(),
    "empty file": st.just(("empty file", b"", "plant")),
    "binary garbage": st.builds(
        lambda b: ("binary garbage", b"\xff" + b, None), st.binary(max_size=200)
    ),
    "random bytes": st.builds(
        lambda b: ("random bytes", b, None), st.binary(min_size=1, max_size=200)
    ),
}


# --------------------------------------------------------------------------- running CLIs

Main = Callable[[Sequence[str]], int]


def run_cli(main: Main, argv: list[str]) -> tuple[int, str]:
    """Exit status and stderr of one in-process command (an exception escapes: a failure)."""
    err, out = io.StringIO(), io.StringIO()
    with redirect_stderr(err), redirect_stdout(out):
        try:
            code = main(argv)
        except SystemExit as exc:  # argparse
            code = int(exc.code or 0)
    return code, err.getvalue()


def check_one_line(prog: str, code: int, err: str, path: str, field: str | None) -> None:
    lines = err.splitlines()
    assert code == 2, (prog, code, err)
    assert len(lines) == 1, (prog, err)
    assert "Traceback" not in err
    line = lines[0]
    assert line.startswith(f"{prog}: {path}: "), (prog, line)
    rest = line[len(f"{prog}: {path}: ") :]
    # FILE: field: problem
    assert re.match(r"^[A-Za-z_][\w.\[\]]*: \S", rest), (prog, line)
    if field is not None:
        named = rest.split(": ", 1)[0]
        assert named == field or named.startswith((field + ".", field + "[")), (field, line)


@pytest.fixture(scope="module")
def good_gains(tmp_path_factory: pytest.TempPathFactory) -> tuple[str, dict[str, Any]]:
    """A valid gains file for device.toml (the nominal LQR schedule: no LMIs)."""
    from tests.helpers import lqr_schedule

    _, schedule = lqr_schedule(str(DEVICE))
    path = tmp_path_factory.mktemp("gains") / "device.json"
    schedule.save(path)
    return str(path), json.loads(path.read_text())


@pytest.fixture(scope="module")
def workdir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("badconfig")


def scenario_commands(path: str, gains: str, out: str) -> list[tuple[str, Main, list[str]]]:
    return [
        ("gcs design", gcs_main, ["design", path, "-o", out, "-q"]),
        ("gcs verify", gcs_main, ["verify", path, "--gains", gains, "--runs", "1", "-q"]),
        (
            "gcs run",
            gcs_main,
            [
                "run",
                "--scenario",
                path,
                "--gains",
                gains,
                "--master",
                "udpin:127.0.0.1:0",
                "--headless",
                "--duration",
                "1",
            ],
        ),
        (
            "sim-vehicle",
            vehicle_main,
            ["--scenario", path, "--out", "udpin:127.0.0.1:0", "--duration", "1"],
        ),
        (
            "sim-link",
            link_main,
            [
                "--scenario",
                path,
                "--a",
                "udpin:127.0.0.1:0",
                "--b",
                "udpout:127.0.0.1:9",
                "--duration",
                "1",
            ],
        ),
    ]


def test_writer_round_trips_the_device_scenario(tmp_path: Path) -> None:
    path = tmp_path / "device.toml"
    path.write_text(to_toml(DEVICE_DATA))
    assert tomllib.loads(path.read_text()) == DEVICE_DATA
    assert load_scenario(path).fingerprint == load_scenario(DEVICE).fingerprint


@pytest.mark.parametrize("family", list(SCENARIO_MUTATIONS))
@BAD
@given(data=st.data())
def test_bad_scenario_is_one_line_naming_file_and_field(
    family: str, data: st.DataObject, good_gains: tuple[str, dict[str, Any]], workdir: Path
) -> None:
    what, content, field = data.draw(SCENARIO_MUTATIONS[family], label=family)
    path = workdir / "bad.toml"
    path.write_bytes(content)
    try:
        load_scenario(path)
    except ScenarioError:
        pass
    else:
        # text-level damage may leave a valid file (a cut after the required tables, a
        # character inside a comment): not a bad file
        assume(field is not None)
        pytest.fail(f"accepted an invalid scenario: {what}")
    out = str(workdir / "out.json")
    for prog, main, argv in scenario_commands(str(path), good_gains[0], out):
        code, err = run_cli(main, argv)
        check_one_line(prog, code, err, str(path), field)
    assert not Path(out).exists()


# --------------------------------------------------------------------------- gains files


def gain_nodes(data: dict[str, Any]) -> list[tuple[Path_, Any]]:
    """Every value of a gains file but the free-form certificate."""
    return [(p, v) for p, v in nodes(data) if p[0] != "certificate"]


#: Fields a gains file may leave out (they have defaults).
#: Fields a gains file may leave out (the link sets: files written before them certify the
#: scenario's own matrices).
OPTIONAL_GAIN_FIELDS = {
    ("timings_s",),
    ("certificate",),
    ("certified", "note"),
    ("certified", "sc_chains"),
    ("certified", "ca_chains"),
}


def gain_field(path: Path_) -> str:
    """How the gains loader names a path: ``gains[2]``, ``certified.box.theta_min``."""
    out = ""
    for p in path:
        if isinstance(p, int):
            out += f"[{p}]"
        else:
            out += f".{p}" if out else p
    return out


GAIN_MUTATIONS = (
    "truncated",
    "non-finite",
    "wrong type",
    "missing",
    "wrong shape",
    "out of range",
    "fingerprint",
    "garbage",
    "unknown",
)


@st.composite
def gain_mutations(
    draw: st.DrawFn, kind: str, data: dict[str, Any], text: str
) -> tuple[str, bytes, tuple[str, ...] | None]:
    """(description, file bytes, acceptable field-name prefixes or None for any)."""
    d = copy.deepcopy(data)
    values = gain_nodes(d)
    if kind == "truncated":
        cut = draw(st.integers(0, len(text.rstrip()) - 1))
        return f"cut at {cut}", text[:cut].encode(), ("json",)
    if kind == "garbage":
        return "garbage", b"\xff" + draw(st.binary(max_size=100)), ("json",)
    if kind == "non-finite":
        path = draw(st.sampled_from([p for p, v in values if is_number(v)]))
        value = draw(st.sampled_from([math.nan, math.inf, -math.inf, 10**400]))
        put(d, path, value)
    elif kind == "wrong type":
        path, old = draw(st.sampled_from(values))
        if path == ("version",):
            value = "1"
        elif old is None:  # an optional bound: any number is valid, so a string
            value = "text"
        else:
            value = draw(other_kind(old))
            if isinstance(old, int) and not isinstance(old, bool) and path != ("dt_s",):
                value = draw(st.sampled_from([float(old) + 0.5, "4", True]))
        put(d, path, value)
    elif kind == "missing":
        keys = [
            p
            for p, _ in values
            if isinstance(p[-1], str) and len(p) <= 3 and p not in OPTIONAL_GAIN_FIELDS
        ]
        path = draw(st.sampled_from(keys))
        del get(d, path[:-1])[path[-1]]
    elif kind == "unknown":
        tables = [p for p, v in values if isinstance(v, dict) and p != ("timings_s",)]
        path = (*draw(st.sampled_from([(), *tables])), "extra_field")
        put(d, path, 1.0)
    elif kind == "out of range":
        path, value = draw(
            st.sampled_from(
                [
                    (("dt_s",), 0.0),
                    (("dt_s",), -0.01),
                    (("dt_s",), 1.5),
                    (("n_ages",), 0),
                    (("n_ages",), -1),
                    (("sc_lag_samples",), -1),
                    (("certified", "ca_arrival"), 1.5),
                    (("certified", "sc_arrival"), -0.2),
                    (("certified", "ca_completions"), -1),
                    (("version",), 2),
                ]
            )
        )
        put(d, path, value)
    elif kind == "fingerprint":
        d["scenario_fingerprint"] = draw(
            st.text("0123456789abcdef", min_size=16, max_size=16).filter(
                lambda f: f != data["scenario_fingerprint"]
            )
        )
        return "another scenario's gains", json.dumps(d).encode(), ("scenario_fingerprint",)
    else:  # wrong shape: the field itself or one whose shape follows from it
        path = draw(
            st.sampled_from(
                [
                    ("ad",),
                    ("bd_nominal",),
                    ("c_nominal",),
                    ("estimator_gain",),
                    ("gains",),
                    ("gains", 0),
                    ("gains", 3),
                    ("certified", "box", "theta_min"),
                    ("certified", "box", "g_sector"),
                ]
            )
        )
        m = get(d, path)
        how = draw(st.sampled_from(["drop row", "drop column", "extra row", "flat", "empty"]))
        if how == "drop row":
            m.pop()
        elif how == "drop column":
            for row in m:
                if isinstance(row, list):
                    row.pop()
            if not isinstance(m[0], list):
                m.pop()
        elif how == "extra row":
            m.append(copy.deepcopy(m[0]))
        elif how == "flat":
            put(d, path, 0.5)
        else:
            put(d, path, [])
        return (
            f"{path}: {how}",
            json.dumps(d).encode(),
            ("ad", "bd_nominal", "c_nominal", "estimator_gain", "gains", "certified.box"),
        )
    return f"{kind}: {path}", json.dumps(d).encode(), (gain_field(path),)


@pytest.mark.parametrize("kind", GAIN_MUTATIONS)
@BAD
@given(data=st.data())
def test_bad_gains_file_is_one_line_naming_file_and_field(
    kind: str, data: st.DataObject, good_gains: tuple[str, dict[str, Any]], workdir: Path
) -> None:
    good_path, good = good_gains
    what, content, fields = data.draw(
        gain_mutations(kind, good, Path(good_path).read_text()), label=kind
    )
    path = workdir / "bad.json"
    path.write_bytes(content)
    fingerprint = load_scenario(DEVICE).fingerprint
    with pytest.raises(UsageError):
        GainSchedule.load(path, fingerprint)
    for prog, argv in [
        (
            "gcs run",
            [
                "run",
                "--scenario",
                str(DEVICE),
                "--gains",
                str(path),
                "--master",
                "udpin:127.0.0.1:0",
                "--headless",
                "--duration",
                "1",
            ],
        ),
        (
            "gcs verify",
            ["verify", str(DEVICE), "--gains", str(path), "--runs", "1", "--no-mss", "-q"],
        ),
    ]:
        code, err = run_cli(gcs_main, argv)
        check_one_line(prog, code, err, str(path), None)
        named = err.splitlines()[0].split(": ")[2]
        assert fields is None or any(covers(named, f) or covers(f, named) for f in fields), (
            what,
            err,
        )


def covers(outer: str, inner: str) -> bool:
    """``inner`` is ``outer`` or a part of it (``ad`` covers ``ad[3]``)."""
    return inner == outer or inner.startswith((outer + ".", outer + "["))


def test_gains_of_another_scenario_are_refused(tmp_path: Path) -> None:
    """A valid schedule designed for tests/data/toy.toml, given with device.toml."""
    from tests.helpers import lqr_schedule

    _, toy = lqr_schedule(str(ROOT / "tests" / "data" / "toy.toml"))
    path = tmp_path / "toy.json"
    toy.save(path)
    code, err = run_cli(
        gcs_main,
        [
            "run",
            "--scenario",
            str(DEVICE),
            "--gains",
            str(path),
            "--master",
            "udpin:127.0.0.1:0",
            "--headless",
        ],
    )
    check_one_line("gcs run", code, err, str(path), "scenario_fingerprint")
    assert "'toy'" in err and "run gcs design again" in err
