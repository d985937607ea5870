"""Snapshot I/O: GADGET HDF5 layout, round trips, multi-file sets, atomic writes, yt and pynbody."""

from __future__ import annotations

import warnings

import h5py
import numpy as np
import pytest

from gpmtree.io.snapshot import SnapshotData, read_snapshot, snapshot_filename, write_snapshot

BOXES = {1: [4.0], 2: [1.0, 0.5], 3: [1.0, 2.0, 0.5]}
UNITS = (3.085678e21, 1.989e43, 1.0e5)
SCENE = '[scene]\nname = "blast"\ngamma = 1.6666666666666667\n'


def make_particles(
    dim: int, n: int, *, bfield: bool = True, seed: int = 1, first_id: int = 1
) -> dict:
    """Particle data as the code holds it: vectors (ndim, N) in Fortran order."""
    rng = np.random.default_rng(seed)
    box = np.asarray(BOXES[dim])
    d = {
        "pos": np.asfortranarray(rng.random((dim, n)) * box[:, None]),
        "vel": np.asfortranarray(rng.normal(size=(dim, n))),
        "mass": np.full(n, 1.0 / n),
        "rho": 1.0 + rng.random(n),
        "u": 1.0 + rng.random(n),
        "h": 0.05 + 0.01 * rng.random(n),
        "ids": np.arange(first_id, first_id + n, dtype=np.int64),
        "pressure": rng.random(n),
    }
    if bfield:
        d["bfield"] = np.asfortranarray(rng.normal(size=(3, n)))
    return d


def write(path, dim: int, parts: dict, **kw):
    args = {
        "time": 0.25,
        "dim": dim,
        "box": BOXES[dim],
        "scene_toml": SCENE,
        "code_version": "0.1.0+test",
        "units": UNITS,
    }
    args.update(kw)
    return write_snapshot(path, **args, **parts)


def split(parts: dict, sl: slice) -> dict:
    return {k: (v[:, sl] if v.ndim == 2 else v[sl]) for k, v in parts.items()}


COSMOLOGY = ("HubbleParam", "Omega0", "OmegaLambda", "OmegaBaryon")


# --------------------------------------------------------------------------------------------------
# format and round trip
# --------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("dim", [1, 2, 3])
def test_round_trip_and_layout(tmp_path, dim):
    n = 37
    parts = make_particles(dim, n)
    path = snapshot_filename(tmp_path / "out" / "snap", 3)
    assert path == tmp_path / "out" / "snap_003.hdf5"
    written = write(path, dim, parts)
    assert written == path and path.is_file()
    assert not list(path.parent.glob("*.tmp"))

    with h5py.File(path, "r") as f:
        a = f["Header"].attrs
        for name in ("NumPart_ThisFile", "NumPart_Total", "NumPart_Total_HighWord"):
            assert a[name].dtype == np.uint32 and a[name].shape == (6,), name
        assert a["NumPart_ThisFile"].tolist() == [n, 0, 0, 0, 0, 0]
        assert a["NumPart_Total"].tolist() == [n, 0, 0, 0, 0, 0]
        assert a["NumPart_Total_HighWord"].tolist() == [0] * 6
        assert a["MassTable"].dtype == np.float64 and a["MassTable"].tolist() == [0.0] * 6
        for name in (
            "Time",
            "Redshift",
            "BoxSize",
            *("UnitLength_in_cm", "UnitMass_in_g", "UnitVelocity_in_cm_per_s"),
        ):
            assert isinstance(a[name], np.float64) and np.ndim(a[name]) == 0, name
        assert a["Time"] == 0.25 and a["Redshift"] == 0.0
        assert a["BoxSize"] == max(BOXES[dim])
        assert a["BoxSizeXYZ"].dtype == np.float64 and a["BoxSizeXYZ"].shape == (3,)
        assert a["BoxSizeXYZ"].tolist() == BOXES[dim] + [0.0] * (3 - dim)
        for name in ("NumFilesPerSnapshot", "Dimension"):
            assert isinstance(a[name], np.int32) and np.ndim(a[name]) == 0, name
        assert a["NumFilesPerSnapshot"] == 1 and a["Dimension"] == dim
        assert (a["UnitLength_in_cm"], a["UnitMass_in_g"], a["UnitVelocity_in_cm_per_s"]) == UNITS
        assert isinstance(a["Code"], bytes) and a["Code"] == b"gpmtree"
        assert isinstance(a["CodeVersion"], bytes) and a["CodeVersion"] == b"0.1.0+test"
        assert not any(c in a for c in COSMOLOGY)
        assert not any(c in f["Parameters"].attrs for c in COSMOLOGY)
        assert f["Parameters"].attrs["SceneTOML"] == SCENE
        assert f["Parameters"].attrs["CodeVersion"] == "0.1.0+test"

        g = f["PartType0"]
        for name in ("Coordinates", "Velocities", "MagneticField"):
            assert g[name].dtype == np.float64 and g[name].shape == (n, 3), name
        for name in ("Masses", "Density", "InternalEnergy", "SmoothingLength", "Pressure"):
            assert g[name].dtype == np.float64 and g[name].shape == (n,), name
        assert g["ParticleIDs"].dtype == np.uint64 and g["ParticleIDs"].shape == (n,)
        np.testing.assert_array_equal(g["Coordinates"][:, :dim], parts["pos"].T)
        np.testing.assert_array_equal(g["Coordinates"][:, dim:], 0.0)
        np.testing.assert_array_equal(g["Velocities"][:, dim:], 0.0)

    s = read_snapshot(path)
    assert isinstance(s, SnapshotData)
    assert s.time == 0.25 and s.dim == dim and s.npart == n
    np.testing.assert_array_equal(s.box, BOXES[dim])
    assert s.pos.shape == s.vel.shape == (dim, n) and s.pos.flags.f_contiguous
    for name, key in [
        ("pos", "pos"),
        ("vel", "vel"),
        ("mass", "mass"),
        ("rho", "rho"),
        ("u", "u"),
        ("h", "h"),
        ("pressure", "pressure"),
        ("bfield", "bfield"),
    ]:
        got = getattr(s, name)
        assert got.dtype == np.float64, name
        np.testing.assert_array_equal(got, parts[key], err_msg=name)
    assert s.ids.dtype == np.uint64
    np.testing.assert_array_equal(s.ids, parts["ids"])
    assert s.bfield.shape == (3, n)
    assert s.scene_toml == SCENE and s.code_version == "0.1.0+test"
    assert s.header["Code"] == "gpmtree" and s.header["Dimension"] == dim


def test_magnetic_field_only_when_given(tmp_path):
    parts = make_particles(2, 10, bfield=False)
    p = write(tmp_path / "hydro.hdf5", 2, parts)
    with h5py.File(p, "r") as f:
        assert "MagneticField" not in f["PartType0"]
    assert read_snapshot(p).bfield is None

    parts = make_particles(2, 10, bfield=True)
    p = write(tmp_path / "mhd.hdf5", 2, parts)
    with h5py.File(p, "r") as f:
        assert f["PartType0/MagneticField"].shape == (10, 3)
    np.testing.assert_array_equal(read_snapshot(p).bfield, parts["bfield"])


def test_accepts_any_array_whose_transpose_is_n_by_ndim(tmp_path):
    n = 8
    parts = make_particles(3, n)
    c_order = {k: (np.ascontiguousarray(v.T).T if v.ndim == 2 else v) for k, v in parts.items()}
    c_order["ids"] = c_order["ids"].astype(np.uint32)
    s = read_snapshot(write(tmp_path / "a.hdf5", 3, c_order))
    np.testing.assert_array_equal(s.pos, parts["pos"])
    # 1-D positions may come as a plain (N,) array
    p1 = make_particles(1, n)
    p1["pos"], p1["vel"] = p1["pos"][0], p1["vel"][0]
    s = read_snapshot(write(tmp_path / "b.hdf5", 1, p1))
    assert s.pos.shape == (1, n)
    np.testing.assert_array_equal(s.pos[0], p1["pos"])


@pytest.mark.parametrize(
    "change, argname",
    [
        ({"dim": 4}, "dim"),
        ({"dim": 0}, "dim"),
        ({"box": [1.0, 1.0]}, "box"),
        ({"box": [1.0, 0.0, 1.0]}, "box"),
        ({"pos": np.zeros((2, 5))}, "pos"),
        ({"vel": np.zeros((3, 4))}, "vel"),
        ({"mass": np.zeros(4)}, "mass"),
        ({"rho": np.zeros((5, 1))}, "rho"),
        ({"u": np.zeros(6)}, "u"),
        ({"h": np.zeros(4)}, "h"),
        ({"pressure": np.zeros(4)}, "pressure"),
        ({"ids": np.arange(4)}, "ids"),
        ({"ids": np.arange(-1, 4)}, "ids"),
        ({"ids": np.zeros(5)}, "ids"),
        ({"bfield": np.zeros((2, 5))}, "bfield"),
        ({"units": (1.0, 1.0)}, "units"),
        ({"num_files": 2, "file_index": 0}, "num_total"),
        ({"num_files": 2, "file_index": 2, "num_total": 10}, "file_index"),
        ({"num_total": 7}, "num_total"),
    ],
)
def test_validation(tmp_path, change, argname):
    args = {"time": 0.0, "dim": 3, "box": [1.0, 1.0, 1.0], **make_particles(3, 5)}
    args.update(change)
    with pytest.raises(ValueError) as exc:
        write_snapshot(tmp_path / "bad.hdf5", **args)
    msg = str(exc.value)
    assert msg.startswith(argname + " ") and "\n" not in msg
    assert not list(tmp_path.iterdir())


def test_snapshot_filename():
    assert snapshot_filename("out/snap", 3).as_posix() == "out/snap_003.hdf5"
    assert snapshot_filename("out/snap", 3, 1, 4).as_posix() == "out/snap_003.1.hdf5"
    assert snapshot_filename("snap", 1234).as_posix() == "snap_1234.hdf5"
    with pytest.raises(ValueError, match="file_index"):
        snapshot_filename("snap", 0, 4, 4)


# --------------------------------------------------------------------------------------------------
# multi-file sets
# --------------------------------------------------------------------------------------------------


def write_two_part_set(tmp_path, n=50, cut=20, dim=3):
    parts = make_particles(dim, n)
    paths = []
    for i, sl in enumerate([slice(0, cut), slice(cut, n)]):
        path = snapshot_filename(tmp_path / "snap", 7, file_index=i, num_files=2)
        paths.append(write(path, dim, split(parts, sl), file_index=i, num_files=2, num_total=n))
    return parts, paths


def test_multi_file_round_trip(tmp_path):
    n, cut = 50, 20
    parts, paths = write_two_part_set(tmp_path, n, cut)
    assert [p.name for p in paths] == ["snap_007.0.hdf5", "snap_007.1.hdf5"]
    for i, p in enumerate(paths):
        with h5py.File(p, "r") as f:
            a = f["Header"].attrs
            assert a["NumFilesPerSnapshot"] == 2
            assert a["NumPart_ThisFile"][0] == (cut if i == 0 else n - cut)
            assert a["NumPart_Total"][0] == n

    for base in (tmp_path / "snap_007", tmp_path / "snap_007.hdf5"):
        s = read_snapshot(base)
        assert s.npart == n and s.pos.shape == (3, n)
        for key in parts:
            np.testing.assert_array_equal(getattr(s, key), parts[key], err_msg=key)

    one = read_snapshot(paths[1])  # an existing file is read alone
    np.testing.assert_array_equal(one.ids, parts["ids"][cut:])

    paths[1].unlink()
    with pytest.raises(FileNotFoundError, match="missing"):
        read_snapshot(tmp_path / "snap_007")


def test_multi_file_high_word_and_naming(tmp_path):
    parts = make_particles(3, 4)
    p = write(tmp_path / "big.1.hdf5", 3, parts, file_index=1, num_files=3, num_total=2**32 + 5)
    with h5py.File(p, "r") as f:
        assert f["Header"].attrs["NumPart_Total"][0] == 5
        assert f["Header"].attrs["NumPart_Total_HighWord"][0] == 1
    with pytest.raises(ValueError, match="path"):
        write(tmp_path / "big.hdf5", 3, parts, file_index=1, num_files=3, num_total=12)


# --------------------------------------------------------------------------------------------------
# atomic writes
# --------------------------------------------------------------------------------------------------


def test_failed_write_leaves_previous_file_intact(tmp_path, monkeypatch):
    path = tmp_path / "snap_000.hdf5"
    old = make_particles(3, 12, seed=1)
    write(path, 3, old)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["snap_000.hdf5"]

    real_create = h5py.Group.create_dataset

    def failing_create(self, name, *args, **kwargs):
        if name == "Density":
            raise RuntimeError("disk full (simulated)")
        return real_create(self, name, *args, **kwargs)

    monkeypatch.setattr(h5py.Group, "create_dataset", failing_create)
    with pytest.raises(RuntimeError, match="simulated"):
        write(path, 3, make_particles(3, 30, seed=2), time=9.0)
    monkeypatch.undo()

    assert sorted(p.name for p in tmp_path.iterdir()) == ["snap_000.hdf5"]  # no .tmp left behind
    s = read_snapshot(path)
    assert s.time == 0.25 and s.npart == 12
    np.testing.assert_array_equal(s.rho, old["rho"])


# --------------------------------------------------------------------------------------------------
# third-party readers
# --------------------------------------------------------------------------------------------------


def _yt():
    yt = pytest.importorskip(
        "yt", reason="yt is not installed; skipping the yt compatibility check"
    )
    yt.set_log_level(40)
    return yt


def _pynbody():
    return pytest.importorskip(
        "pynbody", reason="pynbody is not installed; skipping the pynbody compatibility check"
    )


def test_yt_loads_single_file(tmp_path):
    yt = _yt()
    parts = make_particles(3, 64)
    p = write(snapshot_filename(tmp_path / "snap", 0), 3, parts)
    ds = yt.load(str(p))
    assert type(ds).__name__ == "GadgetHDF5Dataset"
    assert float(ds.current_time.to("code_time")) == pytest.approx(0.25)
    np.testing.assert_allclose(
        ds.domain_width.to("code_length").d, [2.0, 2.0, 2.0]
    )  # cube of BoxSize
    ad = ds.all_data()
    coords = ad[("PartType0", "Coordinates")].to("code_length").d
    assert coords.shape == (64, 3)
    np.testing.assert_allclose(coords, parts["pos"].T, rtol=1e-12)
    ids = ad[("PartType0", "ParticleIDs")].d.astype(np.int64)
    np.testing.assert_array_equal(ids, parts["ids"])
    assert ad[("gas", "density")].shape == (64,)


def test_yt_loads_multi_file(tmp_path):
    yt = _yt()
    parts, paths = write_two_part_set(tmp_path, 50, 20)
    ds = yt.load(str(paths[0]))
    coords = ds.all_data()[("PartType0", "Coordinates")].to("code_length").d
    assert coords.shape == (50, 3)
    order = np.argsort(ds.all_data()[("PartType0", "ParticleIDs")].d)
    np.testing.assert_allclose(coords[order], parts["pos"].T, rtol=1e-12)


def test_pynbody_loads_single_and_multi_file(tmp_path):
    pynbody = _pynbody()
    parts = make_particles(3, 64)
    p = write(snapshot_filename(tmp_path / "single", 0), 3, parts)
    multi_parts, _ = write_two_part_set(tmp_path, 50, 20)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # pynbody warns about datasets without unit attributes
        f = pynbody.load(str(p))
        assert len(f.gas) == 64
        np.testing.assert_allclose(np.asarray(f.gas["pos"]), parts["pos"].T, rtol=1e-12)
        assert float(f.gas["pos"].units.in_units("cm")) == pytest.approx(UNITS[0])
        assert float(f.properties["boxsize"].in_units("cm")) == pytest.approx(2.0 * UNITS[0])

        fm = pynbody.load(str(tmp_path / "snap_007"))  # base name of the set
        assert len(fm.gas) == 50
        np.testing.assert_allclose(np.asarray(fm.gas["pos"]), multi_parts["pos"].T, rtol=1e-12)
        np.testing.assert_array_equal(np.asarray(fm.gas["iord"]), multi_parts["ids"])
