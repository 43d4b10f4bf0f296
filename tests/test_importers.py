"""Tests of vessel4d.io.importers (PLY folders, XYZRGB .npy, trajectories HDF5).

The PLY files are written by a hand-rolled writer (header text + a NumPy
structured array), independently of the ``plyfile`` library the importer uses.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from vessel4d.errors import InputError
from vessel4d.io import read_artifact, write_artifact
from vessel4d.io.importers import (
    EXPORT_RECORD,
    SOURCE_FORMATS,
    import_npy_xyzrgb,
    import_ply_folder,
    import_trajectories_h5,
    load_trajectories,
    read_export_record,
)

SH_C0 = 0.28209479177387814
TOL = dict(rtol=1e-6, atol=1e-6)
NOT_NPY = r"not a readable \.npy array.*pickles are refused"

#: Vertex properties of a 4DGaussians PLY, in file order (3 f_rest per channel here).
FULL_PROPS = (
    ["x", "y", "z", "nx", "ny", "nz", "f_dc_0", "f_dc_1", "f_dc_2"]
    + [f"f_rest_{i}" for i in range(9)]
    + ["opacity", "scale_0", "scale_1", "scale_2", "rot_0", "rot_1", "rot_2", "rot_3"]
)


# ----------------------------------------------------------------------- helpers


def match(path, phrase: str) -> str:
    """Regex: the file name, then (anywhere later) ``phrase`` (already a regex)."""
    return re.escape(Path(path).name) + ".*" + phrase


def gaussian_frame(rng, n: int, props=FULL_PROPS) -> dict[str, np.ndarray]:
    """Random 4DGaussians-like vertex properties (float32) for one frame."""
    values = {name: rng.normal(size=n).astype(np.float32) for name in props}
    for axis in "xyz":
        if axis in values:
            values[axis] = rng.uniform(-2.0, 2.0, n).astype(np.float32)
    for i in range(3):
        if f"scale_{i}" in values:
            values[f"scale_{i}"] = rng.uniform(-5.0, -1.0, n).astype(np.float32)
    if "opacity" in values:
        values["opacity"] = rng.uniform(-4.0, 4.0, n).astype(np.float32)
    return values


def write_ply(path: Path, props: dict[str, np.ndarray], *, ascii: bool = False,
              n: int | None = None) -> Path:
    """Write a PLY file with one float ``vertex`` element (no plyfile involved)."""
    names = list(props)
    count = len(next(iter(props.values()))) if n is None else n
    header = ["ply", f"format {'ascii' if ascii else 'binary_little_endian'} 1.0",
              "comment written by vessel4d tests", f"element vertex {count}"]
    header += [f"property float {name}" for name in names]
    header.append("end_header")
    head = ("\n".join(header) + "\n").encode("ascii")
    if ascii:
        rows = np.stack([np.asarray(props[k], dtype=np.float32) for k in names], axis=1)
        body = "".join(" ".join(f"{v:.9g}" for v in row) + "\n" for row in rows).encode()
    else:
        record = np.empty(count, dtype=[(name, "<f4") for name in names])
        for name in names:
            record[name] = props[name]
        body = record.tobytes()
    path.write_bytes(head + body)
    return path


def expected_from_frames(frames, mm):
    """Closed-form importer output for a list of per-frame property dicts."""
    f0 = frames[0]
    f_dc = np.stack([f0[f"f_dc_{i}"] for i in range(3)], axis=1).astype(np.float64)
    return {
        "positions": np.stack(
            [np.stack([f[a] for a in "xyz"], axis=1).astype(np.float64) * mm for f in frames]),
        "colors": np.clip(0.5 + SH_C0 * f_dc, 0.0, 1.0),
        "opacity": 1.0 / (1.0 + np.exp(-f0["opacity"].astype(np.float64))),
        "scales": np.stack([
            np.exp(np.stack([f[f"scale_{i}"] for i in range(3)], axis=1).astype(np.float64)) * mm
            for f in frames]),
    }


def ply_folder(tmp_path: Path, names=("time_00001.ply", "time_00002.ply"), n=10, seed=0,
               props=FULL_PROPS) -> Path:
    folder = tmp_path / "ply"
    folder.mkdir(exist_ok=True)
    rng = np.random.default_rng(seed)
    for name in names:
        write_ply(folder / name, gaussian_frame(rng, n, props))
    return folder


def xyzrgb(t=4, n=30, seed=1) -> np.ndarray:
    rng = np.random.default_rng(seed)
    arr = np.empty((t, n, 6))
    arr[..., :3] = rng.normal(size=(t, n, 3)) * 3.0
    arr[..., 3:] = rng.uniform(0.0, 1.0, size=(t, n, 3))
    return arr


# ----------------------------------------------------------------- PLY importer


def test_ply_binary_round_trip_numeric_order(tmp_path):
    rng = np.random.default_rng(42)
    folder = tmp_path / "frames"
    folder.mkdir()
    # Frame numbers 10, 2, 1, written out of order: frames must come out as 1, 2, 10.
    # (Unpadded names, where lexicographic order differs, are tested below.)
    numbers = [10, 2, 1]
    frames = {k: gaussian_frame(rng, 50) for k in numbers}
    for k in numbers:
        write_ply(folder / f"time_{k:05d}.ply", frames[k])
    (folder / "cameras.json").write_text("{}")  # not a .ply: ignored
    (folder / "notes_99.txt").write_text("ignored")

    out = import_ply_folder(folder, mm_per_unit=10.0, fps=20.0)
    expected = expected_from_frames([frames[1], frames[2], frames[10]], 10.0)

    assert set(out) == {"positions", "colors", "opacity", "scales", "time_s"}
    assert out["positions"].dtype == np.float32 and out["positions"].shape == (3, 50, 3)
    assert out["colors"].dtype == np.float32 and out["colors"].shape == (50, 3)
    assert out["opacity"].dtype == np.float32 and out["opacity"].shape == (50,)
    assert out["scales"].dtype == np.float32 and out["scales"].shape == (3, 50, 3)
    assert out["time_s"].dtype == np.float64
    for key in ("positions", "colors", "opacity", "scales"):
        np.testing.assert_allclose(out[key], expected[key], **TOL, err_msg=key)
    np.testing.assert_allclose(out["time_s"], [0.0, 0.05, 0.1], rtol=0, atol=1e-12)
    # Colour is clipped into [0, 1] and comes from frame 0 (time_00001.ply).
    assert out["colors"].min() >= 0.0 and out["colors"].max() <= 1.0
    f_dc2 = np.stack([frames[2][f"f_dc_{i}"] for i in range(3)], axis=1)
    assert not np.allclose(out["colors"], np.clip(0.5 + SH_C0 * f_dc2, 0, 1))

    # The output is a valid trajectories artifact.
    path = write_artifact(tmp_path / "traj.h5", "trajectories", out,
                          attrs={"source_format": "ply-4dgs"})
    back = read_artifact(path, "trajectories")
    np.testing.assert_array_equal(back["positions"], out["positions"])


def test_ply_ascii_minimal_properties_and_explicit_time(tmp_path):
    rng = np.random.default_rng(7)
    folder = tmp_path / "ascii"
    folder.mkdir()
    props = ["x", "y", "z", "f_dc_0", "f_dc_1", "f_dc_2", "opacity",
             "scale_0", "scale_1", "scale_2"]  # no normals, f_rest or rotations
    frames = [gaussian_frame(rng, 8, props) for _ in range(2)]
    # Last integer of the stem is the frame number: 3 before 12.
    write_ply(folder / "run2_frame_12.ply", frames[1], ascii=True)
    write_ply(folder / "run2_frame_3.ply", frames[0], ascii=True)

    out = import_ply_folder(folder, mm_per_unit=2.5, time_s=[0.25, 0.75])
    expected = expected_from_frames(frames, 2.5)
    for key in ("positions", "colors", "opacity", "scales"):
        np.testing.assert_allclose(out[key], expected[key], **TOL, err_msg=key)
    np.testing.assert_array_equal(out["time_s"], [0.25, 0.75])


def test_ply_mixed_binary_and_ascii_frames(tmp_path):
    rng = np.random.default_rng(3)
    folder = tmp_path / "mixed"
    folder.mkdir()
    frames = [gaussian_frame(rng, 5) for _ in range(2)]
    write_ply(folder / "f0.ply", frames[0])
    write_ply(folder / "f1.ply", frames[1], ascii=True)
    out = import_ply_folder(folder, fps=10)
    expected = expected_from_frames(frames, 1.0)
    np.testing.assert_allclose(out["positions"], expected["positions"], **TOL)
    np.testing.assert_allclose(out["scales"], expected["scales"], **TOL)


def test_ply_folder_not_found(tmp_path):
    missing = tmp_path / "nowhere"
    with pytest.raises(InputError, match=match(missing, "folder not found")):
        import_ply_folder(missing, fps=10)


def test_ply_path_is_a_file(tmp_path):
    file = tmp_path / "file.ply"
    file.write_text("x")
    with pytest.raises(InputError, match=match(file, "not a folder")):
        import_ply_folder(file, fps=10)


def test_ply_folder_without_ply_files(tmp_path):
    folder = tmp_path / "empty_dir"
    folder.mkdir()
    (folder / "frame_1.txt").write_text("not a ply")
    with pytest.raises(InputError, match=match(folder, r"no \.ply files")):
        import_ply_folder(folder, fps=10)


def test_ply_stem_without_integer(tmp_path):
    folder = ply_folder(tmp_path, names=("time_1.ply", "final.ply"))
    with pytest.raises(InputError, match=match("final.ply", "no frame number")):
        import_ply_folder(folder, fps=10)


def test_ply_duplicate_frame_numbers(tmp_path):
    folder = ply_folder(tmp_path, names=("time_1.ply", "time_001.ply", "time_2.ply"))
    with pytest.raises(InputError, match=r"time_1?\.ply.*frame number 1 .*time_0?01\.ply"):
        import_ply_folder(folder, fps=10)


def test_ply_missing_properties(tmp_path):
    props = [p for p in FULL_PROPS if p not in ("opacity", "scale_1")]
    folder = ply_folder(tmp_path, names=("t_0.ply", "t_1.ply"), props=props)
    phrase = re.escape("missing properties ['opacity', 'scale_1']")
    with pytest.raises(InputError, match=match("t_0.ply", phrase)):
        import_ply_folder(folder, fps=10)


def test_ply_missing_position_in_later_frame(tmp_path):
    folder = ply_folder(tmp_path, names=("t_0.ply",))
    write_ply(folder / "t_1.ply", gaussian_frame(np.random.default_rng(0), 10,
                                                 [p for p in FULL_PROPS if p != "z"]))
    with pytest.raises(InputError, match=match("t_1.ply", re.escape("missing properties ['z']"))):
        import_ply_folder(folder, fps=10)


def test_ply_primitive_count_differs(tmp_path):
    folder = ply_folder(tmp_path, names=("t_0.ply", "t_1.ply"), n=50)
    write_ply(folder / "t_2.ply", gaussian_frame(np.random.default_rng(5), 49))
    with pytest.raises(InputError, match=match("t_2.ply", "49 primitives.*t_0.ply has 50")):
        import_ply_folder(folder, fps=10)


@pytest.mark.parametrize("prop, bad", [("y", np.nan), ("scale_2", np.inf), ("f_dc_1", -np.inf)])
def test_ply_non_finite_values(tmp_path, prop, bad):
    rng = np.random.default_rng(11)
    folder = tmp_path / "nan"
    folder.mkdir()
    write_ply(folder / "t_0.ply", gaussian_frame(rng, 10))
    frame = gaussian_frame(rng, 10)
    frame[prop][4] = bad
    # f_dc is only read from frame 0, positions/scales from every frame.
    name = "t_0.ply" if prop.startswith("f_dc") else "t_1.ply"
    if name == "t_0.ply":
        write_ply(folder / "t_0.ply", frame)
        write_ply(folder / "t_1.ply", gaussian_frame(rng, 10))
    else:
        write_ply(folder / "t_1.ply", frame)
    with pytest.raises(InputError, match=match(name, f"'{prop}' of vertex 4.*finite")):
        import_ply_folder(folder, fps=10)


def test_ply_single_frame(tmp_path):
    folder = ply_folder(tmp_path, names=("time_0.ply",))
    with pytest.raises(InputError, match=match(folder, "1 frame.*at least 2 frames")):
        import_ply_folder(folder, fps=10)


def test_ply_no_primitives(tmp_path):
    folder = tmp_path / "zero"
    folder.mkdir()
    for k in range(2):
        write_ply(folder / f"t_{k}.ply", {p: np.zeros(0, np.float32) for p in FULL_PROPS})
    with pytest.raises(InputError, match=match("t_0.ply", "empty.*at least 1 primitive")):
        import_ply_folder(folder, fps=10)


def test_ply_corrupt_file(tmp_path):
    folder = ply_folder(tmp_path, names=("t_0.ply",))
    (folder / "t_1.ply").write_bytes(b"this is not a ply file\n")
    with pytest.raises(InputError, match=match("t_1.ply", "not a readable PLY")):
        import_ply_folder(folder, fps=10)


def test_ply_truncated_binary_file(tmp_path):
    folder = ply_folder(tmp_path, names=("t_0.ply", "t_1.ply"), n=20)
    data = (folder / "t_1.ply").read_bytes()
    (folder / "t_1.ply").write_bytes(data[:-40])
    with pytest.raises(InputError, match=match("t_1.ply", "not a readable PLY")):
        import_ply_folder(folder, fps=10)


# ----------------------------------------------------------------- time, units


@pytest.mark.parametrize("kwargs, phrase", [
    ({}, "exactly one of fps.*neither"),
    ({"fps": 10, "time_s": [0.0, 1.0]}, "exactly one of fps.*both"),
    ({"fps": 0}, "fps must be a finite number > 0"),
    ({"fps": float("nan")}, "fps must be a finite number > 0"),
    ({"time_s": [0.0, 1.0, 2.0]}, r"time_s has shape \(3,\), expected \(2,\)"),
    ({"time_s": [1.0, 1.0]}, "strictly increasing"),
    ({"time_s": [0.0, np.inf]}, "NaN or inf"),
    ({"fps": 10, "mm_per_unit": 0.0}, "mm_per_unit must be a finite number > 0"),
    ({"fps": 10, "mm_per_unit": -1.0}, "mm_per_unit must be a finite number > 0"),
    ({"fps": 10, "mm_per_unit": float("inf")}, "mm_per_unit must be a finite number > 0"),
])
def test_time_and_unit_arguments(tmp_path, kwargs, phrase):
    folder = ply_folder(tmp_path)
    with pytest.raises(InputError, match=match(folder, phrase)):
        import_ply_folder(folder, **kwargs)
    path = tmp_path / "two.npy"
    np.save(path, xyzrgb(t=2))
    with pytest.raises(InputError, match=match(path, phrase)):
        import_npy_xyzrgb(path, **kwargs)


# ----------------------------------------------------------------- npy importer


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_npy_round_trip(tmp_path, dtype):
    arr = xyzrgb(t=4, n=30).astype(dtype)
    path = tmp_path / "export.npy"
    np.save(path, arr)
    times = [0.0, 0.1, 0.3, 0.7]
    out = import_npy_xyzrgb(path, mm_per_unit=0.5, time_s=times)
    assert set(out) == {"positions", "colors", "time_s"}
    assert out["positions"].dtype == np.float32 and out["positions"].shape == (4, 30, 3)
    assert out["colors"].dtype == np.float32 and out["colors"].shape == (30, 3)
    assert out["time_s"].dtype == np.float64
    np.testing.assert_allclose(out["positions"], arr[..., :3].astype(np.float64) * 0.5, **TOL)
    np.testing.assert_allclose(out["colors"], arr[0, :, 3:], **TOL)
    np.testing.assert_array_equal(out["time_s"], times)

    out_fps = import_npy_xyzrgb(path, mm_per_unit=0.5, fps=4.0)
    np.testing.assert_allclose(out_fps["time_s"], [0.0, 0.25, 0.5, 0.75], atol=1e-12)
    np.testing.assert_array_equal(out_fps["positions"], out["positions"])


def test_npy_integer_xyz(tmp_path):
    arr = np.zeros((2, 3, 6), dtype=np.int16)
    arr[..., :3] = np.arange(18).reshape(2, 3, 3)
    arr[0, :, 3:] = 1
    path = tmp_path / "ints.npy"
    np.save(path, arr)
    out = import_npy_xyzrgb(path, mm_per_unit=2.0, fps=1.0)
    np.testing.assert_allclose(out["positions"], arr[..., :3] * 2.0, **TOL)
    np.testing.assert_allclose(out["colors"], np.ones((3, 3)), **TOL)


def test_npy_not_found(tmp_path):
    path = tmp_path / "missing.npy"
    with pytest.raises(InputError, match=match(path, "file not found")):
        import_npy_xyzrgb(path, fps=10)


@pytest.mark.parametrize("shape", [(4, 30), (4, 30, 5), (2, 4, 30, 6)])
def test_npy_wrong_shape(tmp_path, shape):
    path = tmp_path / "shape.npy"
    np.save(path, np.zeros(shape))
    with pytest.raises(InputError, match=match(path, re.escape("expected (T, N, 6) XYZRGB"))):
        import_npy_xyzrgb(path, fps=10)


def test_npy_rgb_0_255(tmp_path):
    arr = xyzrgb()
    arr[..., 3:] *= 255.0
    path = tmp_path / "rgb255.npy"
    np.save(path, arr)
    with pytest.raises(InputError, match=match(path, r"outside \[0, 1\].*divided by 255")):
        import_npy_xyzrgb(path, fps=10)


def test_npy_negative_rgb(tmp_path):
    arr = xyzrgb()
    arr[0, 3, 4] = -0.01
    path = tmp_path / "rgbneg.npy"
    np.save(path, arr)
    with pytest.raises(InputError, match=match(path, r"outside \[0, 1\]")):
        import_npy_xyzrgb(path, fps=10)


@pytest.mark.parametrize("index, frame", [((2, 7, 1), 2), ((3, 0, 0), 3), ((0, 5, 4), 0)])
def test_npy_non_finite(tmp_path, index, frame):
    arr = xyzrgb()
    arr[index] = np.nan
    arr[3, 1, 2] = np.inf  # a later bad value: the first one is reported
    path = tmp_path / "nan.npy"
    np.save(path, arr)
    phrase = f"frame {frame}, primitive {index[1]}, column {index[2]}"
    with pytest.raises(InputError, match=match(path, phrase)):
        import_npy_xyzrgb(path, fps=10)


def test_npy_single_frame(tmp_path):
    path = tmp_path / "one.npy"
    np.save(path, xyzrgb(t=1))
    with pytest.raises(InputError, match=match(path, "at least 2 frames")):
        import_npy_xyzrgb(path, fps=10)


def test_npy_no_primitives(tmp_path):
    path = tmp_path / "zero.npy"
    np.save(path, np.zeros((3, 0, 6)))
    with pytest.raises(InputError, match=match(path, "at least 1 primitive")):
        import_npy_xyzrgb(path, fps=10)


def test_npy_object_array_is_refused(tmp_path):
    arr = np.empty((2, 3, 6), dtype=object)
    arr[...] = 0.5
    path = tmp_path / "objects.npy"
    np.save(path, arr, allow_pickle=True)
    with pytest.raises(InputError, match=match(path, NOT_NPY)):
        import_npy_xyzrgb(path, fps=10)


def test_npy_pickle_file_is_refused(tmp_path):
    import pickle

    path = tmp_path / "pickled.npy"
    path.write_bytes(pickle.dumps({"positions": [1, 2, 3]}))
    with pytest.raises(InputError, match=match(path, NOT_NPY)):
        import_npy_xyzrgb(path, fps=10)


def test_npy_npz_and_bad_dtype_are_refused(tmp_path):
    npz = tmp_path / "archive.npy"
    with open(npz, "wb") as fh:
        np.savez(fh, a=xyzrgb())
    with pytest.raises(InputError, match=match(npz, r"\.npz archive")):
        import_npy_xyzrgb(npz, fps=10)
    cplx = tmp_path / "complex.npy"
    np.save(cplx, xyzrgb().astype(np.complex64))
    with pytest.raises(InputError, match=match(cplx, "dtype is complex64")):
        import_npy_xyzrgb(cplx, fps=10)


# ------------------------------------------------------------------ h5 importer


def trajectories_data(rng, t=3, n=12):
    return {
        "positions": rng.normal(size=(t, n, 3)).astype(np.float32),
        "colors": rng.uniform(size=(n, 3)).astype(np.float32),
        "opacity": rng.uniform(size=n).astype(np.float32),
        "scales": rng.uniform(0.1, 1.0, size=(t, n, 3)).astype(np.float32),
        "time_s": np.array([0.0, 0.5, 1.25]),
        "valid": rng.uniform(size=(t, n)) > 0.2,
    }


def test_trajectories_h5_round_trip(tmp_path):
    data = trajectories_data(np.random.default_rng(9))
    path = write_artifact(tmp_path / "in.h5", "trajectories", data,
                          attrs={"source_format": "npy-xyzrgb"})
    same = import_trajectories_h5(path)
    assert set(same) == set(data)
    for key, value in data.items():
        np.testing.assert_array_equal(same[key], value, err_msg=key)
        assert same[key].dtype == value.dtype, key

    scaled = import_trajectories_h5(path, mm_per_unit=2.0)
    np.testing.assert_allclose(scaled["positions"], data["positions"] * 2.0, **TOL)
    np.testing.assert_allclose(scaled["scales"], data["scales"] * 2.0, **TOL)
    np.testing.assert_array_equal(scaled["colors"], data["colors"])
    np.testing.assert_array_equal(scaled["time_s"], data["time_s"])
    np.testing.assert_array_equal(scaled["valid"], data["valid"])


def test_trajectories_h5_minimal(tmp_path):
    data = trajectories_data(np.random.default_rng(10))
    data = {k: data[k] for k in ("positions", "colors", "time_s")}
    path = write_artifact(tmp_path / "min.h5", "trajectories", data)
    out = import_trajectories_h5(path, mm_per_unit=0.1)
    assert set(out) == {"positions", "colors", "time_s"}
    np.testing.assert_allclose(out["positions"], data["positions"] * 0.1, **TOL)


def test_trajectories_h5_errors(tmp_path):
    missing = tmp_path / "absent.h5"
    with pytest.raises(InputError, match=match(missing, "file not found")):
        import_trajectories_h5(missing)
    path = write_artifact(tmp_path / "ok.h5", "trajectories",
                          trajectories_data(np.random.default_rng(0)))
    with pytest.raises(InputError, match=match(path, "mm_per_unit must be")):
        import_trajectories_h5(path, mm_per_unit=-2)


def test_trajectories_h5_values_are_checked(tmp_path):
    """Issue 20: colours 0-255, non-increasing or non-finite times and NaN where the
    point is not marked missing are clear errors; NaN where valid = False is missing."""
    rng = np.random.default_rng(3)
    cases = {
        "colors": ("colors", lambda d: d["colors"] * 255, r"colors has values outside \[0, 1\]"
                   r".*divided by 255"),
        "opacity": ("opacity", lambda d: d["opacity"] + 2, r"opacity has values outside"),
        "zero_times": ("time_s", lambda d: np.zeros(3), r"time_s must be strictly increasing"),
        "inf_time": ("time_s", lambda d: np.array([0.0, np.inf, 2.0]), r"time_s contains NaN"),
    }
    for stem, (key, change, message) in cases.items():
        data = trajectories_data(rng)
        data[key] = change(data).astype(data[key].dtype)
        path = write_artifact(tmp_path / f"{stem}.h5", "trajectories", data)
        with pytest.raises(InputError, match=rf"{stem}\.h5.*{message}"):
            import_trajectories_h5(path)
    # NaN in a point marked missing: kept as missing; elsewhere: frame and point named.
    data = trajectories_data(rng)
    data["valid"][:] = True
    data["valid"][1, 4] = False
    data["positions"][1, 4] = np.nan
    path = write_artifact(tmp_path / "missing.h5", "trajectories", data)
    out = import_trajectories_h5(path, mm_per_unit=2.0)
    assert np.isnan(out["positions"][1, 4]).all() and not out["valid"][1, 4]
    np.testing.assert_allclose(out["positions"][0], data["positions"][0] * 2, **TOL)
    data["positions"][2, 7, 1] = np.nan
    path = write_artifact(tmp_path / "nan.h5", "trajectories", data)
    with pytest.raises(InputError, match=r"nan\.h5: dataset positions is NaN or inf at frame 2, "
                                         r"point 7 .*valid = False"):
        import_trajectories_h5(path)
    del data["valid"]
    path = write_artifact(tmp_path / "novalid.h5", "trajectories", data)
    with pytest.raises(InputError, match=r"novalid\.h5: dataset positions is NaN or inf at "
                                         r"frame 1, point 4 \(2 entries\)"):
        import_trajectories_h5(path)


# --------------------------------------------------------------------- dispatch


def test_load_trajectories_dispatch(tmp_path):
    assert SOURCE_FORMATS == ("trajectories-h5", "ply-4dgs", "npy-xyzrgb")
    folder = ply_folder(tmp_path, n=6)
    np.testing.assert_array_equal(
        load_trajectories(folder, "ply-4dgs", mm_per_unit=3.0, fps=5.0)["positions"],
        import_ply_folder(folder, mm_per_unit=3.0, fps=5.0)["positions"])

    npy = tmp_path / "x.npy"
    arr = xyzrgb()
    np.save(npy, arr)
    out = load_trajectories(npy, "npy-xyzrgb", mm_per_unit=0.5, fps=2.0)
    np.testing.assert_allclose(out["positions"], arr[..., :3] * 0.5, **TOL)
    np.testing.assert_allclose(out["time_s"], [0.0, 0.5, 1.0, 1.5], atol=1e-12)

    data = trajectories_data(np.random.default_rng(1))
    h5 = write_artifact(tmp_path / "t.h5", "trajectories", data)
    out = load_trajectories(h5, "trajectories-h5", mm_per_unit=4.0, fps=30.0)
    np.testing.assert_allclose(out["positions"], data["positions"] * 4.0, **TOL)
    np.testing.assert_array_equal(out["time_s"], data["time_s"])  # fps ignored

    with pytest.raises(InputError, match=match(folder, "fps")):
        load_trajectories(folder, "ply-4dgs")


def test_load_trajectories_unknown_format(tmp_path):
    with pytest.raises(InputError, match=r"unknown source_format 'obj'.*"
                       r"'trajectories-h5', 'ply-4dgs', 'npy-xyzrgb'"):
        load_trajectories(tmp_path / "scene.obj", "obj")


# ------------------------------------------------------------------- export record


def write_record(folder: Path, **fields) -> Path:
    """A minimal export-dnerf record (the fields the importer reads)."""
    import yaml

    record = {"frames": {"time_s": [0.0, 0.25]}, "scale_mm_per_unit": 50.0,
              "import_with": {"source_format": "ply-4dgs", "mm_per_unit": 50.0},
              "views": [{"name": "cam1", "split": "train"}, {"name": "cam5", "split": "test"}]}
    record.update(fields)
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / EXPORT_RECORD
    path.write_text(yaml.safe_dump(record))
    return path


def test_export_record_fields(tmp_path):
    path = write_record(tmp_path / "dnerf")
    record = read_export_record(path.parent)
    assert record["path"] == path and record["mm_per_unit"] == 50.0
    assert record["test_views"] == ["cam5"]
    np.testing.assert_array_equal(record["time_s"], [0.0, 0.25])
    folder = ply_folder(tmp_path)
    out = import_ply_folder(folder, export_record=path)
    np.testing.assert_array_equal(out["time_s"], [0.0, 0.25])
    np.testing.assert_allclose(out["positions"],
                               import_ply_folder(folder, mm_per_unit=50.0, fps=4.0)["positions"])
    # The dispatcher passes the record on, and refuses it for formats with no use for it.
    np.testing.assert_array_equal(
        load_trajectories(folder, "ply-4dgs", export_record=path)["time_s"], [0.0, 0.25])
    with pytest.raises(InputError, match="ply-4dgs imports only, not of 'npy-xyzrgb'"):
        load_trajectories(tmp_path / "x.npy", "npy-xyzrgb", fps=1.0, export_record=path)


@pytest.mark.parametrize("fields, phrase", [
    ({"frames": {"time_s": "0, 1"}}, "frames.time_s must be a list of frame times"),
    ({"frames": None}, "frames.time_s must be a list"),
    ({"import_with": {"mm_per_unit": -1}}, "import_with.*mm_per_unit must be a finite"),
    ({"views": [{"name": "cam1"}]}, r"field views must be a list of \{name, split\}"),
    ({"frames": {"time_s": [0.0, 0.0]}}, f"{EXPORT_RECORD}: frames: time_s must be strictly"),
])
def test_export_record_errors(tmp_path, fields, phrase):
    path = write_record(tmp_path / "dnerf", **fields)
    with pytest.raises(InputError, match=phrase):
        import_ply_folder(ply_folder(tmp_path), export_record=path)


def test_export_record_missing_or_not_a_mapping(tmp_path):
    with pytest.raises(InputError, match=f"{EXPORT_RECORD}: export record not found"):
        read_export_record(tmp_path)
    (tmp_path / EXPORT_RECORD).write_text("- a list\n")
    with pytest.raises(InputError, match="expected a mapping"):
        read_export_record(tmp_path)
    (tmp_path / EXPORT_RECORD).write_text("frames: [unclosed\n")
    with pytest.raises(InputError, match="not a readable YAML"):
        read_export_record(tmp_path)


def test_ply_frame_repeated_without_a_record(tmp_path):
    rng = np.random.default_rng(3)
    first, second = gaussian_frame(rng, 8), gaussian_frame(rng, 8)
    folder = tmp_path / "ply"
    folder.mkdir()
    for k, frame in enumerate((first, second, first)):
        write_ply(folder / f"time_{k:05d}.ply", frame)
    with pytest.raises(InputError, match=r"time_00002.ply: every primitive is where it is "
                       r"in time_00000.ply"):
        import_ply_folder(folder, fps=10)
    # One primitive moved is another state: imported.
    moved = dict(first, x=first["x"] + np.float32(1e-3) * (np.arange(8) == 0))
    write_ply(folder / "time_00002.ply", moved)
    assert import_ply_folder(folder, fps=10)["positions"].shape == (3, 8, 3)
