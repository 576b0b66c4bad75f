"""``calib cg`` from the command line on a synthetic dump."""

import h5py
import numpy as np

from calib.cli import main


def write_dump(path, frames):
    with open(path, "w") as fh:
        for step, (pos, vel) in frames:
            fh.write(f"ITEM: TIMESTEP\n{step}\nITEM: NUMBER OF ATOMS\n{len(pos)}\n")
            fh.write("ITEM: BOX BOUNDS ff ff ff\n0 0.02\n0 0.02\n0 0.02\n")
            fh.write("ITEM: ATOMS id type vz vy vx radius mass z y x\n")  # columns found by name
            for i, (p, v) in enumerate(zip(pos, vel, strict=True), start=1):
                fh.write(f"{i} 1 {v[2]} {v[1]} {v[0]} 0.0005 1e-6 {p[2]} {p[1]} {p[0]}\n")


def test_cg_cli_conserves_mass_and_velocity(tmp_path, capsys):
    rng = np.random.default_rng(3)
    pos = rng.uniform(0.004, 0.016, size=(200, 3))
    vel = np.tile([0.1, -0.2, 0.05], (200, 1))
    write_dump(tmp_path / "d.dump", [(0, (pos, vel)), (100, (pos + 0.001, vel))])
    out = tmp_path / "f.h5"
    code = main(
        [
            "cg",
            str(tmp_path / "d.dump"),
            "-o",
            str(out),
            "--cells",
            "10",
            "10",
            "10",
            "--average",
            "--width-factor",
            "2",
        ]
    )
    assert code == 0, capsys.readouterr()
    with h5py.File(out) as h5:
        x, y, z = (h5[f"grid/{a}"][:] for a in "xyz")
        cell = (x[1] - x[0]) * (y[1] - y[0]) * (z[1] - z[0])
        rho = h5["fields/density"][:]
        assert rho.shape[0] == 2
        assert h5["fields/density"].attrs["units"] == "kg/m3"
        np.testing.assert_allclose(rho.sum(axis=(1, 2, 3)) * cell, 200e-6, rtol=1e-9)
        v = h5["fields/velocity"][0]
        mask = rho[0] > 1e-3 * rho[0].max()
        np.testing.assert_allclose(
            v[mask], np.broadcast_to([0.1, -0.2, 0.05], v[mask].shape), rtol=1e-9
        )
        assert "fields_mean" in h5
    assert "2 frame(s) on a 10x10x10 grid" in capsys.readouterr().out


def test_cg_cli_bad_input(tmp_path, capsys):
    assert (
        main(
            [
                "cg",
                str(tmp_path / "missing.dump"),
                "-o",
                str(tmp_path / "f.h5"),
                "--cells",
                "4",
                "4",
                "4",
            ]
        )
        == 2
    )
    assert "no such dump file" in capsys.readouterr().err
    (tmp_path / "d.dump").write_text("ITEM: TIMESTEP\n0\n")
    assert main(["cg", str(tmp_path / "d.dump"), "-o", str(tmp_path / "f.h5")]) == 2
    assert "exactly one of --spacing-mm or --cells" in capsys.readouterr().err
    assert not (tmp_path / "f.h5").exists()
