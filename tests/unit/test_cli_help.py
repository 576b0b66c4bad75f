"""What ``calib --help``, ``calib --version`` and each command's help tell a new user."""

import importlib.metadata
from pathlib import Path

from calib.cli import main


def test_version_is_the_installed_package_version(capsys):
    assert main(["--version"]) == 0
    assert capsys.readouterr().out.strip() == f"calib {importlib.metadata.version('calib')}"


def test_top_level_help_names_the_rigs_and_the_workflow(capsys):
    assert main(["--help"]) == 0
    text = " ".join(capsys.readouterr().out.split())
    for word in (
        "FT4 BFE",
        "compressibility",
        "shear cell",
        "heap",
        "screening",
        "posterior",
        "dosing wheel",
        "coarse",
    ):
        assert word in text, word


COMMANDS = {
    # command: the files its help names
    ("simulate",): ("result.json", "in.liggghts", "ft4.csv"),
    ("run", "plackett-burman"): ("design.csv", "responses.csv", "effects.csv", "estimate.toml"),
    ("optimise",): ("history.csv", "calibrated.toml", "proposals.json"),
    ("posterior",): ("posterior.csv", "posterior.json", "calibrated.toml", "[uncertainty]"),
    ("twin",): ("experiment.toml", "truth.toml"),
    ("evaluate",): ("evaluations.csv",),
    ("noise",): ("noise.csv", "noise.json"),
    ("cg",): ("HDF5", "--vtk", "--plots", "particles.dump", "contacts_pp.dump"),
    ("bfe",): ("writes no file",),
    ("contact",): ("contact.csv",),
    ("dosing", "run"): ("particles.dump", "contacts_pp.dump", "contacts_pw.dump", "result.json"),
    ("dosing", "analyse"): ("RUN_DIR/analysis",),
    ("dosing", "compare"): ("--out",),
}


def help_of(capsys, *command):
    assert main([*command, "--help"]) == 0
    return " ".join(capsys.readouterr().out.split())


def test_command_summaries_are_whole_sentences(capsys):
    for group in ([], ["run"], ["dosing"]):
        assert main([*group, "--help"]) == 0
        listing = capsys.readouterr().out.split("Commands:")[1]
        for line in listing.strip().splitlines():
            assert line.count("(") == line.count(")"), line
        if not group:
            assert "cg Coarse-grain LIGGGHTS dumps" in " ".join(listing.split())


def test_every_command_names_its_files_and_exit_codes(capsys):
    for command, files in COMMANDS.items():
        text = help_of(capsys, *command)
        for name in files:
            assert name in text, (command, name)
        assert "Exit codes: 0 done;" in text, command
        assert "2 bad input" in text and "128+N interrupted by signal N" in text, command
    assert "3 the run budget" in help_of(capsys, "optimise")
    assert "1 some runs failed" in help_of(capsys, "dosing", "run")
    assert "1 some runs failed" in help_of(capsys, "run", "plackett-burman")
    assert "1 " not in help_of(capsys, "cg").split("Exit codes:")[1]


def test_cg_help_has_a_readable_metavar(capsys):
    text = help_of(capsys, "cg")
    assert "<list[" not in text and "DUMP" in text


def test_a_failed_twin_simulation_exits_1(tmp_path, monkeypatch, capsys):
    import calib.study.twin as twin

    def failed(experiment, values, workspace, binary, **kw):
        return tmp_path / "run", {"status": "failed", "reason": "LIGGGHTS stopped"}

    monkeypatch.setattr(twin, "simulate", failed)
    monkeypatch.setenv("CALIB_LIGGGHTS", "/bin/true")
    experiment = Path(__file__).parents[2] / "experiments" / "quickstart"
    code = main(
        ["twin", str(experiment), "--out", str(tmp_path / "t"), "--workspace", str(tmp_path)]
    )
    err = capsys.readouterr().err
    assert code == 1, err
    assert "the twin simulation failed (LIGGGHTS stopped)" in err


def test_version_of_a_source_tree_that_is_not_installed(monkeypatch, capsys):
    import calib

    def missing(name):
        raise importlib.metadata.PackageNotFoundError(name)

    monkeypatch.setattr(importlib.metadata, "version", missing)
    assert main(["--version"]) == 0
    assert capsys.readouterr().out == f"calib {calib.__version__} (not installed)\n"
