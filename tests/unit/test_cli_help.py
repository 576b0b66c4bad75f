"""What ``calib --help``, ``calib --version`` and each command's help tell a new user."""

import importlib.metadata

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
