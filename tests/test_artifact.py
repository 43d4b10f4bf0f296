"""HDF5 artifacts: attributes, determinism, atomicity, reader checks, spec vs docs."""

from __future__ import annotations

import hashlib
import json
import re
from pathlib import Path

import h5py
import numpy as np
import pytest

import vessel4d
from vessel4d.errors import InputError
from vessel4d.io import FORMATS, read_artifact, sha256_path, write_artifact

REPO = Path(__file__).resolve().parents[1]


def _trajectories(seed=0, n_frames=4, n_points=500):
    rng = np.random.default_rng(seed)
    return {
        "positions": rng.normal(size=(n_frames, n_points, 3)),
        "colors": rng.random((n_points, 3)),
        "opacity": rng.random(n_points),
        "scales": rng.random((n_frames, n_points, 3)),
        "time_s": np.arange(n_frames) / 20.0,
        "valid": rng.random((n_frames, n_points)) > 0.1,
    }


def _digest(path):
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def test_root_and_dataset_attributes(tmp_path):
    source = tmp_path / "source.bin"
    source.write_bytes(b"hello")
    path = write_artifact(tmp_path / "t.h5", "trajectories", _trajectories(),
                          params={"b": 2, "a": [1, 2]}, inputs={"source": source},
                          attrs={"source_format": "npy-xyzrgb"})
    with h5py.File(path, "r") as fh:
        assert fh.attrs["vessel4d-format"] == "trajectories"
        assert fh.attrs["format-version"] == FORMATS["trajectories"].version
        assert fh.attrs["vessel4d-version"] == vessel4d.__version__
        assert json.loads(fh.attrs["params"]) == {"a": [1, 2], "b": 2}
        assert json.loads(fh.attrs["inputs"]) == {
            "source": hashlib.sha256(b"hello").hexdigest()}
        for name, ds in (("positions", fh["positions"]), ("scales", fh["scales"])):
            assert list(ds.attrs["dims"]) == ["frame", "primitive", "xyz"], name
            assert ds.attrs["unit"] == "mm"
            assert ds.attrs["doc"]
        assert fh["positions"].dtype == np.float32
        assert fh["time_s"].attrs["unit"] == "s"
        assert fh["valid"].dtype == bool


def test_round_trip_values(tmp_path):
    data = _trajectories()
    write_artifact(tmp_path / "t.h5", "trajectories", data)
    art = read_artifact(tmp_path / "t.h5", "trajectories")
    np.testing.assert_allclose(art["positions"], data["positions"].astype(np.float32))
    np.testing.assert_array_equal(art["valid"], data["valid"])
    np.testing.assert_allclose(art["time_s"], data["time_s"], rtol=0, atol=0)
    assert art.params == {} and art.format.name == "trajectories"


def test_identical_content_gives_identical_bytes(tmp_path):
    write_artifact(tmp_path / "a.h5", "trajectories", _trajectories(), params={"x": 1})
    write_artifact(tmp_path / "b.h5", "trajectories", _trajectories(), params={"x": 1})
    assert _digest(tmp_path / "a.h5") == _digest(tmp_path / "b.h5")
    write_artifact(tmp_path / "c.h5", "trajectories", _trajectories(seed=1), params={"x": 1})
    assert _digest(tmp_path / "a.h5") != _digest(tmp_path / "c.h5")


def test_failed_write_leaves_nothing_and_keeps_old_file(tmp_path):
    target = tmp_path / "t.h5"
    write_artifact(target, "trajectories", _trajectories())
    before = _digest(target)
    bad = _trajectories()
    bad["colors"] = bad["colors"][:10]  # inconsistent primitive count
    with pytest.raises(ValueError, match="primitive"):
        write_artifact(target, "trajectories", bad)
    assert _digest(target) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["t.h5"]


def test_interrupted_write_is_atomic(tmp_path, monkeypatch):
    import vessel4d.io.artifact as artifact

    def explode(*args, **kwargs):
        raise RuntimeError("disk full")

    monkeypatch.setattr(artifact, "_write_dataset", explode)
    with pytest.raises(RuntimeError):
        write_artifact(tmp_path / "t.h5", "trajectories", _trajectories())
    assert list(tmp_path.iterdir()) == []


def test_writer_rejects_unknown_dataset_and_missing_required(tmp_path):
    data = _trajectories()
    with pytest.raises(KeyError, match="not part of"):
        write_artifact(tmp_path / "t.h5", "trajectories", {**data, "extra": np.zeros(3)})
    del data["time_s"]
    with pytest.raises(ValueError, match="time_s"):
        write_artifact(tmp_path / "t.h5", "trajectories", data)


def test_reader_names_file_format_found_and_expected(tmp_path):
    path = write_artifact(tmp_path / "t.h5", "trajectories", _trajectories())
    with pytest.raises(InputError, match=r"t\.h5.*'trajectories'.*expected 'graph'"):
        read_artifact(path, "graph")
    with h5py.File(path, "a") as fh:
        fh.attrs["format-version"] = "2.0.0"
    with pytest.raises(InputError, match=r"t\.h5.*'2\.0\.0'.*1\.x"):
        read_artifact(path, "trajectories")


def test_reader_rejects_missing_file_non_hdf5_and_missing_dataset(tmp_path):
    with pytest.raises(InputError, match="not found"):
        read_artifact(tmp_path / "nope.h5", "tracks")
    (tmp_path / "text.h5").write_text("not hdf5")
    with pytest.raises(InputError, match="not a readable HDF5"):
        read_artifact(tmp_path / "text.h5", "tracks")
    path = write_artifact(tmp_path / "t.h5", "trajectories", _trajectories())
    with h5py.File(path, "a") as fh:
        del fh["colors"]
    with pytest.raises(InputError, match="'colors' is missing"):
        read_artifact(path, "trajectories")


def test_sha256_of_folder_changes_with_names_and_content(tmp_path):
    folder = tmp_path / "plys"
    folder.mkdir()
    (folder / "a.ply").write_bytes(b"1")
    first = sha256_path(folder)
    (folder / "a.ply").write_bytes(b"2")
    second = sha256_path(folder)
    (folder / "a.ply").rename(folder / "b.ply")
    third = sha256_path(folder)
    assert len({first, second, third}) == 3


def test_sha256_of_folder_is_the_same_through_links_and_snakemake_markers(tmp_path):
    # A folder output taken from Snakemake's cache is a link into it (or holds links),
    # and may carry Snakemake's .snakemake_timestamp marker: same content, same digest.
    real = tmp_path / "cache" / "recording"
    (real / "cam1").mkdir(parents=True)
    (real / "cam1" / "000000.png").write_bytes(b"png")
    (real / "recording.yaml").write_text("fps: 20\n")
    expected = sha256_path(real)
    linked_dir = tmp_path / "a" / "recording"
    linked_dir.parent.mkdir()
    linked_dir.symlink_to(real, target_is_directory=True)
    linked_files = tmp_path / "b" / "recording"
    (linked_files / "cam1").mkdir(parents=True)
    (linked_files / "cam1" / "000000.png").symlink_to(real / "cam1" / "000000.png")
    (linked_files / "recording.yaml").symlink_to(real / "recording.yaml")
    (linked_files / ".snakemake_timestamp").write_bytes(b"")
    assert sha256_path(linked_dir) == sha256_path(linked_files) == expected
    (linked_files / "extra.txt").write_text("x")
    assert sha256_path(linked_files) != expected


def test_docs_listing_matches_the_spec():
    from vessel4d.io.formats import spec_markdown

    doc = (REPO / "docs" / "artifacts.md").read_text()
    match = re.search(r"<!-- BEGIN GENERATED: spec_markdown\(\) -->\n(.*)<!-- END GENERATED -->",
                      doc, re.S)
    assert match, "docs/artifacts.md lost its generated section"
    assert match.group(1) == spec_markdown(), "regenerate docs/artifacts.md (see its header)"
    for spec in FORMATS.values():
        for ds in spec.datasets:
            assert f"`{ds.name}`" in doc


def test_streamed_writer_matches_whole_writer_and_is_deterministic(tmp_path):
    from vessel4d.io import ArtifactWriter, open_artifact

    rng = np.random.default_rng(3)
    masks = rng.random((2, 5, 40, 30)) > 0.5
    small = {"coverage": masks.mean(axis=(2, 3)), "flicker": np.zeros((2, 5), bool),
             "view_names": ["a", "b"], "time_s": np.arange(5) / 10.0}
    paths = []
    for k in range(2):
        path = tmp_path / f"m{k}.h5"
        with ArtifactWriter(path, "masks", data=small, streamed={"masks": masks.shape},
                            params={"x": 1}) as w:
            for t in range(5):
                w["masks"][:, t] = masks[:, t]
        paths.append(path)
    assert paths[0].read_bytes() == paths[1].read_bytes()
    art = read_artifact(paths[0], "masks")
    np.testing.assert_array_equal(art["masks"], masks)
    assert list(art["view_names"]) == ["a", "b"]
    with open_artifact(paths[0], "masks") as lazy:
        np.testing.assert_array_equal(lazy["masks"][1, 3], masks[1, 3])
        assert lazy["masks"].chunks[:2] == (1, 1)


def test_streamed_writer_leaves_nothing_on_error(tmp_path):
    from vessel4d.io import ArtifactWriter

    path = tmp_path / "m.h5"
    small = {"coverage": np.zeros((1, 2)), "flicker": np.zeros((1, 2), bool),
             "view_names": ["a"], "time_s": np.arange(2.0)}
    with pytest.raises(RuntimeError):
        with ArtifactWriter(path, "masks", data=small, streamed={"masks": (1, 2, 4, 4)}) as w:
            w["masks"][0, 0] = True
            raise RuntimeError("stage failed")
    assert list(tmp_path.iterdir()) == []
    with pytest.raises(ValueError, match="dimension 'frame'"):
        ArtifactWriter(path, "masks", data=small, streamed={"masks": (1, 3, 4, 4)})
