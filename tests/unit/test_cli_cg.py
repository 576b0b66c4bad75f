"""``calib cg`` from the command line on a synthetic dump."""

import h5py
import numpy as np
import pytest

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
        # float32 storage: seven significant digits
        np.testing.assert_allclose(rho.sum(axis=(1, 2, 3)) * cell, 200e-6, rtol=1e-5)
        v = h5["fields/velocity"][0]
        mask = rho[0] > 1e-3 * rho[0].max()
        np.testing.assert_allclose(
            v[mask], np.broadcast_to([0.1, -0.2, 0.05], v[mask].shape), rtol=1e-6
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
    both = ["--spacing-mm", "1", "--cells", "4", "4", "4"]
    assert main(["cg", str(tmp_path / "d.dump"), "-o", str(tmp_path / "f.h5"), *both]) == 2
    assert "at most one of --spacing-mm or --cells" in capsys.readouterr().err
    assert not (tmp_path / "f.h5").exists()
    for option, value, said in (
        ("--every", "0", "--every: must be at least 1"),
        ("--max-size", "lots", "--max-size: not a size: 'lots'"),
    ):
        assert (
            main(["cg", str(tmp_path / "d.dump"), "-o", str(tmp_path / "f.h5"), option, value]) == 2
        )
        err = capsys.readouterr().err
        assert said in err and err.count("\n") == 1, err


def four_frames(tmp_path):
    rng = np.random.default_rng(5)
    pos = rng.uniform(0.008, 0.012, size=(100, 3))  # a small cloud in a 20 mm box
    vel = np.zeros((100, 3))
    write_dump(tmp_path / "d.dump", [(s, (pos, vel)) for s in (0, 100, 200, 300)])
    return tmp_path / "d.dump"


def test_cg_defaults_grid_from_kernel_width_and_extent_float32_gzip(tmp_path, capsys):
    dump = four_frames(tmp_path)
    out = tmp_path / "new" / "dir" / "f.h5"  # the directory is made, as --vtk's and --plots' are
    assert (
        main(["cg", str(dump), "-o", str(out), "--every", "2", "--plots", str(tmp_path / "p")]) == 0
    )
    text = capsys.readouterr().out
    assert text.startswith("expected output: ")
    with h5py.File(out) as h5:
        rho = h5["fields/density"]
        assert rho.dtype == np.float32 and rho.compression == "gzip"
        assert list(h5["timestep"][:]) == [0, 200]  # one frame in two
        width = h5.attrs["width_m"]
        assert width == pytest.approx(3 * 0.0005)
        spacing = h5["grid"].attrs["spacing"]
        np.testing.assert_allclose(spacing, width, rtol=0.2)  # spacing ~ the kernel width
        # the grid covers the cloud and the kernel's cut-off around it, not the 20 mm box
        lower, upper = h5["grid"].attrs["lower"], h5["grid"].attrs["upper"]
        assert np.all(lower > 0.0005) and np.all(upper < 0.0195)
        assert np.all(lower <= 0.008 - 2.9 * width) and np.all(upper >= 0.012 + 2.9 * width)
    assert (tmp_path / "p").is_dir()


def test_cg_refuses_an_output_above_max_size(tmp_path, capsys):
    dump = four_frames(tmp_path)
    out = tmp_path / "f.h5"
    args = ["cg", str(dump), "-o", str(out), "--spacing-mm", "0.1"]
    assert main([*args, "--max-size", "1MB"]) == 2
    captured = capsys.readouterr()
    expected = captured.out.split("expected output: ")[1].split(" (")[0]
    assert captured.err == (
        f"calib: error: --max-size: the output would be {expected}, above 1 MB: give a coarser "
        "--spacing-mm or --cells, --every N, or a larger --max-size\n"
    )
    assert not out.exists() and list(tmp_path.iterdir()) == [dump]
    assert main([*args, "--max-size", "1GB", "--every", "4"]) == 0
    assert out.is_file()
