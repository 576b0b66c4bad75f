"""The contract every registered rig keeps, whatever its physics: a spec that survives JSON and
names one run, a parse that turns an empty or a killed run directory into a failed result (never
an exception), observables that each carry a unit.

Parametrised over ``rig_names()``: a rig registered later is covered as soon as it is given a
spec recipe in ``RECIPES`` (and fails here until it is).

A killed run is made from the rig's own rendered deck: every ``print "CALIB ..."`` line, every
``fix ave/time``/``fix print`` file and every ``dump`` it writes gets synthetic rows of the
deck's own columns, then each file is cut off mid-line (or left empty), as LIGGGHTS leaves them
when it dies.
"""

from __future__ import annotations

import fnmatch
import json
import re
from collections.abc import Callable
from pathlib import Path

import pytest

from calib.config.experiment import load_experiment
from calib.material.properties import Material
from calib.rigs import CalibratedRig, get_rig, rig_names
from calib.rigs.contact.run import contact_spec
from calib.runs import liggghts
from calib.runs.spec import run_id
from calib.study import trial
from calib.study.calibrated import material_source

BUILD = "LIGGGHTS (Version test build)"
REPO = Path(__file__).resolve().parents[2]
DOSING_TOML = REPO / "experiments" / "dosing_quickstart" / "calibrated.toml"


def _experiment_spec(name: str) -> Callable[[], dict]:
    def make() -> dict:
        exp = load_experiment(REPO / "experiments" / name)
        return trial.first_spec(exp, exp.values_at(), build=BUILD)

    return make


def _dosing_spec() -> dict:
    rig, source = get_rig("dosing_wheel"), material_source(DOSING_TOML)
    return rig.spec(
        rig.settings("tiny"),
        source.material,
        preset="tiny",
        seed=1,
        numerics=source.numerics,
        build=BUILD,
    )


def _contact_spec(model: str, pair: str) -> Callable[[], dict]:
    values = {"surface_energy": 0.01} if model == "eepa" else {}
    return lambda: contact_spec(Material.build(model, values), pair=pair, radius_m=1e-3)


#: rig name -> {case: a function making one spec of it}; the FT4 both as the paper's single
#: descent and as the whole test cycle (more traverses, more files)
RECIPES: dict[str, dict[str, Callable[[], dict]]] = {
    "ft4_bfe": {
        "quickstart": _experiment_spec("quickstart"),
        "cycle": _experiment_spec("quickstart_cycle"),
    },
    "compressibility": {"quickstart": _experiment_spec("quickstart_compressibility")},
    "shear_cell": {"quickstart": _experiment_spec("quickstart_shear_cell")},
    "heap": {"quickstart": _experiment_spec("quickstart_heap")},
    "dosing_wheel": {"tiny": _dosing_spec},
    "contact": {
        "eepa": _contact_spec("eepa", "sphere-sphere"),
        "hertz_wall": _contact_spec("hertz_sjkr2", "sphere-wall"),
    },
}


def _recipes(name: str) -> dict[str, Callable[[], dict]]:
    if name not in RECIPES:
        pytest.fail(
            f"rig {name!r} is registered but has no spec recipe in RECIPES: add one "
            "so that the rig contract covers it"
        )
    return RECIPES[name]


_SPECS: dict[tuple[str, str], dict] = {}


def _spec(name: str, case: str) -> dict:
    """One spec of the recipe (made once per test process; a deep copy each time)."""
    if (name, case) not in _SPECS:
        _SPECS[name, case] = _recipes(name)[case]()
    return json.loads(json.dumps(_SPECS[name, case]))


def test_every_recipe_names_a_registered_rig():
    assert sorted(RECIPES) == rig_names()


# --- (a) the spec -------------------------------------------------------------------------------
@pytest.mark.parametrize("name", rig_names())
def test_a_spec_survives_json_and_names_one_run(name, tmp_path):
    """spec.json names the same run and renders the same deck; the same recipe, the same id."""
    rig = get_rig(name)
    for case, make in _recipes(name).items():
        spec = make()
        assert spec["deck"] == name, case
        text = json.dumps(spec, allow_nan=False)  # what spec.json holds
        back = json.loads(text)
        assert run_id(back) == run_id(spec), case
        assert run_id(make()) == run_id(spec), f"{case}: the same recipe twice, two run ids"
        # the run planned from spec.json is the run planned from the spec: the same deck
        first = rig.write(tmp_path / case / "spec", rig.plan_from_spec(spec)).read_text()
        again = rig.write(tmp_path / case / "json", rig.plan_from_spec(back)).read_text()
        assert first == again, case


# --- (b) an empty run directory -----------------------------------------------------------------
def _assert_failed(result, where: str) -> None:
    assert isinstance(result, dict), where
    assert result.get("status") == "failed", f"{where}: {result.get('status')!r}"
    assert isinstance(result.get("reason"), str) and result["reason"].strip(), where


@pytest.mark.parametrize("name", rig_names())
def test_an_empty_run_directory_is_a_failed_result(name, tmp_path):
    """A run that never started (no deck, no output): failed, with a reason; no plan given."""
    rig = get_rig(name)
    for case in _recipes(name):
        run_dir = tmp_path / case
        run_dir.mkdir()
        _assert_failed(rig.parse(run_dir, _spec(name, case)), f"{name} {case}, empty directory")


# --- (c) a killed run ---------------------------------------------------------------------------
_VARIABLE = re.compile(r"\$\(([^)]*)\)|\$\{([^}]*)\}")
_PRINT = re.compile(r'^print\s+"(CALIB [^"]*)"', re.M)
_AVE_TIME = re.compile(r"^fix\s+\S+\s+\S+\s+ave/time(?:\s+\d+){3}\s+(.+?)\s+file\s+(\S+)", re.M)
_FIX_PRINT = re.compile(r'^fix\s+\S+\s+\S+\s+print\s+\d+\s+"([^"]*)"\s+file\s+(\S+)(.*)$', re.M)
_DUMP = re.compile(r"^dump\s+\S+\s+\S+\s+(custom|local)\s+\d+\s+(\S+)\s+(.+)$", re.M)
_INTEGER = ("atoms", "step", "escaped", "id", "mol", "type")
ROWS = 6


def _number(name: str, row: int) -> str:
    """A value as LIGGGHTS prints it: counts as integers, the rest with an exponent (so that a cut
    can leave ``1.2e-``)."""
    if any(word in name for word in _INTEGER):
        return str(100 * (row + 1) + 7)
    return f"{1.234567 * (row + 1):.7g}e-05"


def _substitute(text: str, row: int = 0) -> str:
    return _VARIABLE.sub(lambda m: _number(m.group(1) or m.group(2), row), text)


def _dump(kind: str, columns: list[str]) -> str:
    count, header = (
        ("NUMBER OF ATOMS", "ATOMS") if kind == "custom" else ("NUMBER OF ENTRIES", "ENTRIES")
    )
    lines = []
    for step in (1000, 2000):
        lines += [
            "ITEM: TIMESTEP",
            str(step),
            f"ITEM: {count}",
            str(ROWS),
            "ITEM: BOX BOUNDS ff ff ff",
            "-0.02 0.02",
            "-0.02 0.02",
            "0 0.05",
            f"ITEM: {header} {' '.join(columns)}",
        ]
        lines += [" ".join(_number(c, row) for c in columns) for row in range(ROWS)]
    return "\n".join(lines) + "\n"


def deck_outputs(deck: str) -> dict[str, str]:
    """What a finished run of ``deck`` would leave: each file it writes, with synthetic rows of the
    deck's own columns, and the screen and log with its CALIB lines."""
    screen = [
        "LIGGGHTS (Version test build)",
        "INFO: Particle insertion ins: inserted 100 particle templates (mass 1.234567e-05)",
    ]
    screen += [_substitute(line) for line in _PRINT.findall(deck)]
    files = {
        liggghts.SCREEN: "\n".join(screen) + "\n",
        liggghts.LOG: "\n".join(screen) + "\n",
        liggghts.STDERR: "ERROR: Lost atoms: original 1000 current 998 (../thermo.cpp:404)\n",
    }
    for values, name in _AVE_TIME.findall(deck):
        columns = values.split()
        rows = [
            f"{1000 * (row + 1)} " + " ".join(_number(c, row) for c in columns)
            for row in range(ROWS)
        ]
        files[name] = f"# Time-averaged data for fix\n# TimeStep {' '.join(columns)}\n"
        files[name] += "\n".join(rows) + "\n"
    for line, name, rest in _FIX_PRINT.findall(deck):
        title = re.search(r'title\s+"([^"]*)"', rest)
        rows = [_substitute(line, row) for row in range(ROWS)]
        files[name] = (f"{title.group(1)}\n" if title else "") + "\n".join(rows) + "\n"
    for kind, name, columns in _DUMP.findall(deck):
        files[name] = _dump(kind, columns.split())
    return files


def cut_line(text: str, at: int, keep: int | None = None) -> str:
    """``text`` cut inside its line ``at``, ``keep`` characters of that line kept (half of it by
    default; at least one, never the whole line: the lines after it and its newline are gone)."""
    lines = text.splitlines(keepends=True)
    line = lines[at].rstrip("\n")
    keep = len(line) // 2 if keep is None else keep
    return "".join(lines[:at]) + line[: max(1, min(keep, len(line) - 1))]


def cut_mid_line(text: str, fraction: float) -> str:
    """``text`` cut in the middle of its line at ``fraction`` of its lines."""
    n = len(text.splitlines())
    return cut_line(text, min(int(fraction * n), n - 1))


def _screen_cuts(screen: str) -> list[str]:
    """The screen cut inside each CALIB line: after its key (a marker without its values), and in
    the middle of its last word."""
    lines = screen.splitlines(keepends=True)
    cuts = []
    for at, line in enumerate(lines):
        words = line.split()
        if words[0] != "CALIB":
            continue
        head, last = "".join(lines[:at]), line.rstrip("\n")
        cuts.append(head + last[: len("CALIB ") + len(words[1])])
        if len(words) > 2:
            cuts.append(head + last[: len(last) - len(words[-1]) // 2])
    return cuts


#: where a cut leaves a number unreadable or a row short: after an exponent's "e", after its
#: sign, after a decimal point, before a space
_NUMBER_CUTS = (r"\de(?=[-+]?\d)", r"e[-+](?=\d)", r"\.(?=\d)", r"\S(?= )")


def _cut_at_last(text: str, pattern: str) -> str:
    """``text`` cut in its middle line just after the last match of ``pattern`` (in the middle
    of that line when nothing matches)."""
    lines = text.splitlines()
    at = min(len(lines) // 2, len(lines) - 1)
    found = list(re.finditer(pattern, lines[at]))
    return cut_line(text, at, found[-1].end() if found else None)


def _placeholder(pattern: str) -> str:
    """A file name matching an output pattern the deck does not write (parse writes it)."""
    return pattern.replace("*", "_01").replace("?", "1")


def _killed_runs(rig, deck: str) -> list[tuple[str, dict[str, str]]]:
    """(what was cut, {file: content}) of runs killed at different points."""
    full = deck_outputs(deck)
    for pattern in rig.outputs:
        if not any(fnmatch.fnmatch(f, pattern) for f in full):
            full[_placeholder(pattern)] = "time_s,value\n0.001,1.5\n0.002,1.7\n"
    screens = _screen_cuts(full[liggghts.SCREEN]) or [cut_mid_line(full[liggghts.SCREEN], 0.5)]
    runs = [("every file empty", dict.fromkeys(full, ""))]
    for fraction in (0.2, 0.5, 0.8):
        runs.append(
            (
                f"every file cut at {fraction:g}",
                {f: cut_mid_line(text, fraction) for f, text in full.items()},
            )
        )
    for pattern in _NUMBER_CUTS:
        runs.append(
            (
                f"every file cut in its middle line after {pattern!r}",
                {f: _cut_at_last(text, pattern) for f, text in full.items() if text},
            )
        )
    for others in (0.0, 0.5):
        for k, screen in enumerate(screens):
            files = {f: cut_mid_line(text, others) if others else "" for f, text in full.items()}
            files[liggghts.SCREEN] = files[liggghts.LOG] = screen
            runs.append(
                (f"screen cut {k} ({screen.splitlines()[-1]!r}), outputs cut at {others:g}", files)
            )
    return runs


@pytest.mark.parametrize("name", rig_names())
def test_every_output_the_deck_writes_is_one_of_the_rigs_outputs(name, tmp_path):
    """A run started again removes the files of its last attempt: ``outputs`` covers them all."""
    rig = get_rig(name)
    for case in _recipes(name):
        spec = _spec(name, case)
        deck = rig.write(tmp_path / case, rig.plan_from_spec(spec)).read_text()
        written = set(deck_outputs(deck)) - {liggghts.SCREEN, liggghts.LOG, liggghts.STDERR}
        assert written, f"{case}: the deck writes no output this test knows how to fake"
        for f in written:
            assert any(fnmatch.fnmatch(f, p) for p in rig.outputs), f"{case}: {f} not in outputs"


@pytest.mark.filterwarnings("ignore:loadtxt. input contained no data")  # an empty contact_raw.txt
@pytest.mark.parametrize("name", rig_names())
def test_a_killed_run_is_a_failed_result(name, tmp_path):
    """The deck rendered, then each file LIGGGHTS writes cut off mid-line or empty: parse returns
    a failed result with a reason, never raises."""
    rig = get_rig(name)
    for case in _recipes(name):
        spec = _spec(name, case)
        plan = rig.plan_from_spec(spec)
        run_dir = tmp_path / case
        deck = rig.write(run_dir, plan).read_text()
        for what, files in _killed_runs(rig, deck):
            for f, text in files.items():
                (run_dir / f).write_text(text)
            where = f"{name} {case}, {what}"
            try:
                result = rig.parse(run_dir, spec, plan)
            except Exception as exc:  # the contract: a failure is a result
                pytest.fail(f"{where}: parse raised {type(exc).__name__}: {exc}")
            _assert_failed(result, where)


# --- (d) the observables ------------------------------------------------------------------------
def _shipped_configurations(name: str) -> list:
    """The rig as each shipped experiment's measurements configure it (the FT4 cycle adds
    observables)."""
    out = []
    for path in sorted((REPO / "experiments").glob("*/experiment.toml")):
        out += [m.rig for m in load_experiment(path.parent).measurements if m.rig_name == name]
    return out


@pytest.mark.parametrize("name", rig_names())
def test_every_observable_has_a_unit_and_a_name_of_its_own(name):
    _recipes(name)
    rig = get_rig(name)
    for r in [rig, *_shipped_configurations(name)]:
        names = list(r.observables)
        assert names, f"{name}: no observables"
        for obs, unit in r.observables.items():
            assert isinstance(obs, str) and re.fullmatch(r"[A-Za-z][A-Za-z0-9_]*", obs), obs
            assert isinstance(unit, str) and unit.strip(), f"{name}: {obs} has no unit"
        # one name per quantity, whatever its case (columns of history.csv, keys of result.json)
        assert len({n.lower() for n in names}) == len(names), names
        if isinstance(r, CalibratedRig):
            responses = r.response_names()
            assert len(set(responses)) == len(responses), responses
            assert set(responses) <= set(names), set(responses) - set(names)
            assert set(r.main_responses) <= set(names), r.main_responses
            assert set(r.plotted_responses) <= set(names), r.plotted_responses
