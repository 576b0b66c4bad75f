"""The documentation against the code: every key the loader accepts has its reference entry, every
``calib`` command line of README.md and docs/ is one the command line accepts (with paths that
exist), every relative link and image resolves, and the site builds with ``mkdocs build
--strict`` (whose generated command-line page names every command)."""

from __future__ import annotations

import html.parser
import itertools
import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import markdown
import pytest
import yaml
from typer.testing import CliRunner

from calib.cli.app import app, click_command
from calib.config import experiment as ex
from calib.errors import CalibError
from calib.rigs import CalibratedRig, get_rig, rig_names
from calib.study.calibrated import material_source

ROOT = Path(__file__).resolve().parents[2]
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]
CALIBRATED = [n for n in rig_names() if isinstance(get_rig(n), CalibratedRig)]
#: a command's parameters that name what it writes (a later command of the page may read them)
OUTPUTS = {"out", "workspace", "vtk", "plots"}
#: a command's parameters that name something of the machine, not of the repository
MACHINE = {"liggghts"}
#: the pages docs/gen/NAME.py writes at build time (docs/reference/NAME.md)
GENERATED = {ROOT / "docs" / "reference" / f"{p.stem}.md" for p in (ROOT / "docs/gen").glob("*.py")}


# --- (a) every key the loader accepts has a reference entry -----------------------------------


def _known(load) -> set[str]:
    """The keys a loader accepts, from its own refusal of an unknown one."""
    with pytest.raises(CalibError) as info:
        load()
    message = str(info.value)
    assert "unknown field 'zz_unknown'" in message, message
    return set(message.rsplit("known: ", 1)[1].split(", "))


def _experiment(tmp_path: Path, text: str):
    (tmp_path / "experiment.toml").write_text(
        text + "[parameters.friction]\nlow = 0.1\nhigh = 0.5\n"
    )
    return lambda: ex.load_experiment(tmp_path)


def test_every_table_of_the_reference_has_its_keys_documented():
    assert set(ex.KEY_DOCS) == set(ex.TABLE_KEYS)
    for table, keys in ex.TABLE_KEYS.items():
        assert set(ex.KEY_DOCS[table]) == set(keys), table


@pytest.mark.parametrize(
    "table, text",
    [
        ("", "zz_unknown = 1\n"),
        (
            "parameters.NAME",
            "[parameters.restitution]\nlow = 1\nhigh = 2\nzz_unknown = 1\n",
        ),
        ("material.NAME", "[material]\ndensity = { value = 2500, zz_unknown = 1 }\n"),
        ("calibration", "[calibration]\nzz_unknown = 1\n"),
        ("numerics", "[numerics]\nzz_unknown = 1\n"),
        ("measurements", '[[measurements]]\nrig = "ft4_bfe"\nzz_unknown = 1\n'),
    ],
)
def test_every_key_the_loader_accepts_is_documented(tmp_path, table, text):
    known = _known(_experiment(tmp_path, text))
    tables = {get_rig(n).settings_table for n in CALIBRATED}
    assert known - tables == set(ex.KEY_DOCS[table])


@pytest.mark.parametrize("name", CALIBRATED)
def test_every_key_of_a_rigs_tables_is_documented(tmp_path, name):
    rig = get_rig(name)
    settings = _known(lambda: rig.load_settings(tmp_path, {"zz_unknown": 1}))
    assert settings == set(rig.settings_keys) == set(rig.settings_docs)
    measured = _known(lambda: rig.load_measurement(tmp_path, {"zz_unknown": 1}))
    assert measured == set(rig.measured_keys) == set(rig.measured_docs)


# --- (b) every command line of the pages is one calib accepts --------------------------------


def _shell_lines(page: Path) -> list[tuple[int, str]]:
    """(line number, command) of every command of the page's ```shell fences, ``\\`` continuations
    joined."""
    out, fence, pending = [], None, None
    for number, line in enumerate(page.read_text().splitlines(), 1):
        stripped = line.strip()
        if fence is None:
            m = re.match(r"(`{3,}|~{3,})\s*(\w*)", stripped)
            if m:
                fence = (m.group(1), m.group(2) in ("shell", "bash", "sh"))
            continue
        if stripped.startswith(fence[0]) and stripped.strip(fence[0][0]) == "":
            fence = None
            continue
        if not fence[1]:
            continue
        if pending is not None:
            pending = (pending[0], pending[1] + " " + stripped)
        else:
            pending = (number, stripped)
        if pending[1].endswith("\\"):
            pending = (pending[0], pending[1][:-1].rstrip())
        else:
            out.append(pending)
            pending = None
    return out


def _parse(args: list[str]):
    """The innermost command's context of ``calib ARGS``, each group's subcommand resolved as click
    itself does (its parameters converted and checked: a usage error raises)."""
    command = click_command
    ctx = command.make_context("calib", args, resilient_parsing=False)
    while hasattr(command, "resolve_command"):
        _, command, rest = command.resolve_command(ctx, [*ctx._protected_args, *ctx.args])
        ctx = command.make_context(command.name, rest, parent=ctx, resilient_parsing=False)
    return ctx


def _paths(value) -> list[Path]:
    values = value if isinstance(value, (list, tuple)) else [value]
    return [v for v in values if isinstance(v, Path)]


def _written(ctx) -> list[Path]:
    """What the command writes: its outputs, and the default workspace calib-runs/<name>."""
    out = [p for name in OUTPUTS & set(ctx.params) for p in _paths(ctx.params[name])]
    experiment = ctx.params.get("experiment_dir")
    if "workspace" in ctx.params and ctx.params["workspace"] is None and experiment is not None:
        try:
            name = ex.load_experiment(ROOT / experiment).name
        except CalibError:
            name = Path(experiment).name
        out.append(Path("calib-runs") / name)
    return out


#: calib's default workspace root: what the runs write, never in the repository
WORKSPACES = Path("calib-runs")


def _shell_writes(words: list[str]) -> list[Path]:
    """What a page's non-calib command line creates: ``cp``'s and ``mkdir``'s targets, a
    redirection's file."""
    out = [Path(w) for a, w in itertools.pairwise(words) if a in (">", ">>")]
    args = [w for w in words[1:] if not w.startswith("-")]
    if words[0] == "cp" and args:
        out.append(Path(args[-1]))
    if words[0] == "mkdir":
        out += [Path(a) for a in args]
    return out


def _exists(path: Path, written: list[Path]) -> bool:
    """The path is in the repository (a glob matches there), under calib's workspace root or
    under what an earlier command of the page writes."""
    if any(path == w or w in path.parents for w in [*written, WORKSPACES]):
        return True
    if any(c in str(path) for c in "*?["):
        return bool(list(ROOT.glob(str(path))))
    return (ROOT / path).exists()


def _command_lines():
    for page in PAGES:
        lines = _shell_lines(page)
        if any(c.startswith("calib ") for _, c in lines):
            yield pytest.param(page, lines, id=str(page.relative_to(ROOT)))


@pytest.mark.parametrize("page, lines", list(_command_lines()))
def test_every_command_line_of_the_pages_is_accepted(page, lines):
    wrong, written = [], []
    for number, line in lines:
        if not line.startswith("calib "):
            written += _shell_writes(shlex.split(line, comments=True) or [""])
            continue
        where = f"{page.relative_to(ROOT)}:{number}: {line}"
        try:
            ctx = _parse(shlex.split(line, comments=True)[1:])
        except Exception as exc:  # click's usage errors (typer vendors click)
            wrong.append(f"{where}\n    {type(exc).__name__}: {exc}")
            continue
        for name, value in ctx.params.items():
            if name in OUTPUTS | MACHINE:
                continue
            for path in _paths(value):
                if not _exists(path, written):
                    wrong.append(f"{where}\n    {path}: no such file in the repository")
        wrong += _set_values(ctx, where)
        written += _written(ctx)
    assert wrong == [], "\n".join(wrong)


def _set_values(ctx, where: str) -> list[str]:
    """A command's ``--set NAME=VALUE`` checked as the command checks it before it runs anything
    (the name one of the source's parameters or material properties, the value in its range)."""
    source = ctx.params.get("experiment_dir") or ctx.params.get("experiment_or_material")
    if not ctx.params.get("set_") or source is None:
        return []
    try:
        material_source(ROOT / source, ctx.params["set_"])
    except CalibError as exc:
        return [f"{where}\n    {exc}"]
    return []


# --- (c) every relative link and image resolves -------------------------------------------------


class _Refs(html.parser.HTMLParser):
    """The links, images and element ids of a rendered page."""

    def __init__(self):
        super().__init__()
        self.refs, self.ids = [], set()

    def handle_starttag(self, tag, attrs):
        attrs = dict(attrs)
        if "id" in attrs:
            self.ids.add(attrs["id"])
        if tag == "a" and attrs.get("href"):
            self.refs.append(attrs["href"])
        if tag == "img" and attrs.get("src"):
            self.refs.append(attrs["src"])


def _render(page: Path) -> _Refs:
    """The page as the site's Markdown (mkdocs.yml's extensions) renders it."""
    config = yaml.safe_load((ROOT / "mkdocs.yml").read_text())
    names, configs = [], {}
    for ext in config["markdown_extensions"]:
        name, options = next(iter(ext.items())) if isinstance(ext, dict) else (ext, {})
        names.append(name)
        configs[name] = dict(options or {})
    configs.setdefault("pymdownx.snippets", {})["base_path"] = [str(ROOT)]
    refs = _Refs()
    refs.feed(markdown.markdown(page.read_text(), extensions=names, extension_configs=configs))
    return refs


def test_every_relative_link_and_image_of_the_pages_resolves():
    rendered = {page: _render(page) for page in PAGES}
    wrong = []
    for page, refs in rendered.items():
        for ref in refs.refs:
            if re.match(r"[a-z][a-z0-9+.-]*:", ref) or ref.startswith("//"):
                continue  # a web address
            target, _, anchor = ref.partition("#")
            path = (page.parent / target).resolve() if target else page
            if path in GENERATED:
                continue  # its anchors are the strict build's to check
            if not path.is_file():
                wrong.append(f"{page.relative_to(ROOT)}: {ref}: no such file")
            elif anchor and path.suffix == ".md":
                ids = rendered[path].ids if path in rendered else _render(path).ids
                if anchor not in ids:
                    wrong.append(f"{page.relative_to(ROOT)}: {ref}: no heading #{anchor}")
    assert wrong == [], "\n".join(wrong)


# --- (d) the site builds strictly, and its command-line page names every command ---------------


@pytest.fixture(scope="module")
def site(tmp_path_factory):
    """``mkdocs build --strict`` into a temporary directory: (its exit code and log, the site)."""
    out = tmp_path_factory.mktemp("site")
    env = {**os.environ, "PYTHONPATH": str(ROOT), "NO_MKDOCS_2_WARNING": "1"}
    env["DISABLE_MKDOCS_2_WARNING"] = "true"
    build = subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir", str(out)],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )
    return build, out


@pytest.mark.xdist_group("docs")
def test_the_site_builds_strictly(site):
    build, _ = site
    assert build.returncode == 0, build.stdout + build.stderr


def _command_paths(command, path: str) -> list[str]:
    subcommands = getattr(command, "commands", {})
    return [path] + [
        p for name, c in subcommands.items() for p in _command_paths(c, f"{path} {name}")
    ]


@pytest.mark.xdist_group("docs")
def test_the_cli_page_names_every_command(site):
    _, out = site
    page = out / "reference" / "cli" / "index.html"
    assert page.is_file(), "the build wrote no reference/cli page"
    refs = _Refs()
    refs.feed(page.read_text())
    help_ = CliRunner().invoke(app, ["--help"]).output
    listed = re.findall(r"^  (\S+)\s", help_.split("Commands:", 1)[1], flags=re.M)
    groups = [c for c in click_command.commands.values() if getattr(c, "commands", None)]
    assert groups, "calib has no command groups"
    expected = _command_paths(click_command, "calib")
    assert {f"calib {name}" for name in listed} <= set(expected)
    missing = [p for p in expected if p.replace(" ", "-") not in refs.ids]
    assert missing == []


def test_every_generated_reference_page_has_one_title(site):
    """A help text or docstring rendered as markdown must not make headings of its own (a wrapped
    line that starts with ``#`` becomes one and breaks the page's contents)."""
    _, out = site
    for page in sorted((out / "reference").glob("*/index.html")):
        titles = re.findall(r"<h1[ >]", page.read_text())
        assert len(titles) == 1, f"{page.relative_to(out)}: {len(titles)} <h1> headings"
