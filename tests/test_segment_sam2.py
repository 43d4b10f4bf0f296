"""SAM2 video-predictor backend, end to end with randomly initialised weights.

No checkpoint can be downloaded here, so the model is SAM 2.1 Hiera-T with random
weights (fixed seed), saved as a ``{"model": state_dict}`` checkpoint. That proves the
integration (config, checkpoint, frames, prompts, propagation, union, threshold), not
segmentation quality. The model runs at 128 px instead of 1024 px to keep the tests
fast; the weights are resolution independent, so the same checkpoint also loads into
the bundled 1024 px config.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from vessel4d.errors import InputError
from vessel4d.io.prompts import Prompt

TINY = "configs/sam2.1/sam2.1_hiera_t.yaml"
SIZE = 128
# The same small-resolution model expressed as Hydra overrides of the bundled config,
# for sam2's own predictor (the peer); our backend gets it as a YAML file path.
_ATTENTION = "++model.memory_attention.layer.{}.feat_sizes=[{},{}]"
OVERRIDES = [f"++model.image_size={SIZE}",
             _ATTENTION.format("self_attention", SIZE // 16, SIZE // 16),
             _ATTENTION.format("cross_attention", SIZE // 16, SIZE // 16)]
T, H, W = 3, 72, 96


def _prompt(frame, points, labels, box=None, object_id=1):
    return Prompt(frame=frame, points=np.asarray(points, dtype=float).reshape(-1, 2),
                  labels=np.asarray(labels, dtype=int),
                  box=None if box is None else np.asarray(box, dtype=float),
                  object_id=object_id)


# A prompt on frame 0 and a re-prompt (positive + negative click) on frame 2.
PROMPTS = [_prompt(0, [[30, 35]], [1]), _prompt(2, [[45, 35], [90, 5]], [1, 0])]


@pytest.fixture(scope="module", autouse=True)
def _one_torch_thread():
    """One intra-op thread: on a loaded 2-core machine torch's spinning worker threads
    made these tests 3-5x slower (17 s with one thread, 47-96 s with two)."""
    try:
        import torch
    except ImportError:
        yield
        return
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


@pytest.fixture(scope="module")
def sam2_env(tmp_path_factory):
    """Small config file and two random checkpoints (seeds 0 and 1)."""
    torch = pytest.importorskip("torch")
    sam2 = pytest.importorskip("sam2")
    from sam2.build_sam import build_sam2_video_predictor

    folder = tmp_path_factory.mktemp("sam2")
    text = (Path(sam2.__path__[0]) / TINY).read_text()
    small = text.replace("image_size: 1024", f"image_size: {SIZE}").replace(
        "feat_sizes: [64, 64]", f"feat_sizes: [{SIZE // 16}, {SIZE // 16}]")
    assert small.count(f"[{SIZE // 16}, {SIZE // 16}]") == 2 and f"image_size: {SIZE}" in small
    config = folder / "sam2.1_hiera_t_small.yaml"
    config.write_text(small)
    checkpoints = []
    for seed in (0, 1):
        torch.manual_seed(seed)
        model = build_sam2_video_predictor(TINY, ckpt_path=None, device="cpu")
        path = folder / f"random_seed{seed}.pt"
        torch.save({"model": model.state_dict()}, path)
        checkpoints.append(path)
    return {"torch": torch, "config": config, "checkpoints": checkpoints, "folder": folder}


@pytest.fixture(scope="module")
def frames():
    """A red bar moving right over a textured grey background, (T, H, W, 3) uint8."""
    rng = np.random.default_rng(7)
    video = np.empty((T, H, W, 3), dtype=np.uint8)
    yy, xx = np.mgrid[0:H, 0:W]
    for t in range(T):
        image = 60 + 40 * np.sin(xx / 7.0 + yy / 11.0)[..., None] + rng.normal(0, 6, (H, W, 3))
        bar = (np.abs(yy - 35) < 8) & (xx > 10 + 8 * t) & (xx < 60 + 8 * t)
        image[bar] = (210, 50, 40)
        video[t] = np.clip(image, 0, 255).astype(np.uint8)
    return video


def _logits(frames, prompts, checkpoint, config):
    from vessel4d.segment import sam2 as backend

    predictor = backend.load_video_predictor(checkpoint=checkpoint, model_config=config)
    order, out = [], np.zeros((len(frames),) + frames.shape[1:3], dtype=np.float32)
    for t, logits in backend._iter_video_logits(predictor, frames, prompts, progress=False):
        order.append(t)
        out[t] = logits
    return order, out


@pytest.fixture(scope="module")
def reference(sam2_env, frames):
    """Our backend's per-frame logits with checkpoint seed 0."""
    return _logits(frames, PROMPTS, sam2_env["checkpoints"][0], sam2_env["config"])


class _LazyFrames:
    """Shape, dtype, len and per-frame indexing only, like an h5py dataset."""

    def __init__(self, array):
        self._array, self.shape, self.dtype = array, array.shape, array.dtype

    def __len__(self):
        return len(self._array)

    def __getitem__(self, t):
        return self._array[t]


def test_masks_shape_dtype_and_determinism(sam2_env, frames, reference):
    from vessel4d.segment.sam2 import sam2_video_masks

    kwargs = dict(checkpoint=sam2_env["checkpoints"][0], model_config=sam2_env["config"],
                  progress=False)
    first = sam2_video_masks(frames, PROMPTS, **kwargs)
    # Same inputs again, this time as a lazy per-frame array-like (as an h5py dataset).
    second = sam2_video_masks(_LazyFrames(frames.copy()), list(PROMPTS), **kwargs)
    assert first.shape == (T, H, W) and first.dtype == bool
    np.testing.assert_array_equal(first, second)
    # The masks are exactly the thresholded logits of the propagation.
    order, logits = reference
    assert order == [0, 1, 2]
    np.testing.assert_array_equal(first, logits > 0.0)
    # Random weights still give logits on both sides of 0 (a real, non-constant output).
    assert logits.min() < 0.0 < logits.max() and np.isfinite(logits).all()
    # The video path never needs torchvision (which does not import beside CPU torch).
    assert "torchvision" not in sys.modules


def test_mask_threshold(sam2_env, frames, reference):
    from vessel4d.segment.sam2 import sam2_video_masks

    _, logits = reference
    threshold = float(np.median(logits))
    masks = sam2_video_masks(frames, PROMPTS, checkpoint=sam2_env["checkpoints"][0],
                             model_config=sam2_env["config"], mask_threshold=threshold,
                             progress=False)
    np.testing.assert_array_equal(masks, logits > threshold)
    assert 0.4 < masks.mean() < 0.6


def test_matches_sam2_own_predictor(sam2_env, frames, reference):
    """Peer: sam2's own builder/loader/init_state on a JPEG folder, same clicks."""
    torch = sam2_env["torch"]
    from PIL import Image
    from sam2.build_sam import build_sam2_video_predictor

    folder = sam2_env["folder"] / "peer_jpeg"
    folder.mkdir(exist_ok=True)
    for t, image in enumerate(frames):
        Image.fromarray(image).save(folder / f"{t:05d}.jpg", quality=100, subsampling=0)
    peer = build_sam2_video_predictor(TINY, ckpt_path=str(sam2_env["checkpoints"][0]),
                                      device="cpu", hydra_overrides_extra=OVERRIDES)
    assert peer.image_size == SIZE
    state = peer.init_state(str(folder))
    for p in PROMPTS:
        peer.add_new_points_or_box(state, frame_idx=p.frame, obj_id=p.object_id,
                                   points=p.points.astype(np.float32),
                                   labels=p.labels.astype(np.int32))
    expected = np.zeros((T, H, W), dtype=np.float32)
    with torch.inference_mode():
        for t, _, logits in peer.propagate_in_video(state):
            expected[t] = logits.amax(dim=0)[0].numpy()
    _, ours = reference
    np.testing.assert_allclose(ours, expected, rtol=0, atol=1e-5)


def test_checkpoint_is_really_used(sam2_env, frames, reference):
    _, other = _logits(frames, PROMPTS, sam2_env["checkpoints"][1], sam2_env["config"])
    _, ours = reference
    # Different random weights: logits differ everywhere by far more than float noise.
    difference = np.abs(other - ours)
    assert np.median(difference) > 1e-3
    assert (difference > 1e-5).mean() > 0.99


def test_bundled_config_name_loads_the_same_weights(sam2_env):
    torch = sam2_env["torch"]
    from hydra.core.global_hydra import GlobalHydra

    from vessel4d.segment.sam2 import load_video_predictor

    # A YAML path first (swaps Hydra's global state), then a bundled name: both work.
    by_path = load_video_predictor(checkpoint=sam2_env["checkpoints"][0],
                                   model_config=sam2_env["config"])
    assert GlobalHydra.instance().is_initialized()
    by_name = load_video_predictor(checkpoint=sam2_env["checkpoints"][0], model_config=TINY)
    assert (by_path.image_size, by_name.image_size) == (SIZE, 1024)
    assert not by_name.training
    saved = torch.load(sam2_env["checkpoints"][0], map_location="cpu", weights_only=True)["model"]
    loaded = by_name.state_dict()
    assert set(saved) == set(loaded)
    assert all(torch.equal(saved[k], loaded[k]) for k in saved)


def test_bundled_config_end_to_end_at_full_resolution(sam2_env, frames):
    """The bundled name at sam2's own 1024 px, one frame (a smoke test of that path)."""
    from vessel4d.segment.sam2 import sam2_video_masks

    masks = sam2_video_masks(frames[:1], PROMPTS[:1], checkpoint=sam2_env["checkpoints"][0],
                             model_config=TINY, progress=False)
    assert masks.shape == (1, H, W) and masks.dtype == bool


def test_union_over_objects_with_a_box_prompt(sam2_env, frames, reference):
    """Two object ids: the mask is the union, i.e. the max over per-object logits."""
    ck, config = sam2_env["checkpoints"][0], sam2_env["config"]
    second = _prompt(0, np.zeros((0, 2)), [], box=[10, 27, 60, 43], object_id=2)
    _, alone = _logits(frames, [second], ck, config)
    _, first = reference
    assert np.abs(alone - first).max() > 1e-2  # the box object is a different object
    from vessel4d.segment.sam2 import sam2_video_masks

    # SAM2 tracks objects independently (non_overlap_masks is off by default), so the
    # union of both objects is the union of the two single-object runs.
    both = np.maximum(first, alone)
    masks = sam2_video_masks(frames, PROMPTS + [second], checkpoint=ck, model_config=config,
                             progress=False)
    clear = np.abs(both) > 1e-4  # float noise of batching two objects
    assert clear.mean() > 0.99
    np.testing.assert_array_equal(masks[clear], (both > 0.0)[clear])


def test_propagation_covers_frames_before_first_prompt(sam2_env, frames):
    ck, config = sam2_env["checkpoints"][0], sam2_env["config"]
    order, logits = _logits(frames, [_prompt(1, [[40, 35]], [1])], ck, config)
    assert order == [1, 2, 0]  # forward from frame 1, then backward to frame 0
    assert np.all(logits[0] != 0.0)  # frame 0 was really predicted, not left empty


def _state_dict(sam2_env):
    torch = sam2_env["torch"]
    return torch.load(sam2_env["checkpoints"][0], map_location="cpu", weights_only=True)["model"]


def test_mismatched_checkpoint_is_an_input_error(sam2_env, frames, tmp_path):
    torch = sam2_env["torch"]
    from vessel4d.segment.sam2 import load_video_predictor, sam2_video_masks

    state = _state_dict(sam2_env)
    state.pop("no_mem_embed")
    state["not_a_sam2_weight"] = torch.zeros(3)
    state["obj_ptr_proj.layers.0.weight"] = torch.zeros(5, 5)
    bad = tmp_path / "mismatch.pt"
    torch.save({"model": state}, bad)
    with pytest.raises(InputError) as info:
        sam2_video_masks(frames, PROMPTS, checkpoint=bad, model_config=sam2_env["config"],
                         progress=False)
    message = str(info.value)
    assert str(bad) in message and "sam2.1_hiera_t_small.yaml" in message
    assert "1 missing keys (no_mem_embed)" in message
    assert "1 unexpected keys (not_a_sam2_weight)" in message
    assert "obj_ptr_proj.layers.0.weight (5, 5) vs (256, 256)" in message

    flat = tmp_path / "flat.pt"  # a bare state dict, not {"model": ...}
    torch.save({"no_mem_embed": torch.zeros(1, 1, 256)}, flat)
    with pytest.raises(InputError, match="'model' entry"):
        load_video_predictor(checkpoint=flat, model_config=sam2_env["config"])
    with pytest.raises(InputError, match="not found"):
        load_video_predictor(checkpoint=tmp_path / "absent.pt", model_config=TINY)
    garbage = tmp_path / "garbage.pt"
    garbage.write_bytes(b"not a checkpoint")
    with pytest.raises(InputError, match="garbage.pt: not a"):
        load_video_predictor(checkpoint=garbage, model_config=TINY)


class _NotAWeight:
    """Arbitrary object: a weights-only load must refuse to unpickle it."""


def test_checkpoint_with_pickled_objects_is_refused(sam2_env, tmp_path):
    torch = sam2_env["torch"]
    from vessel4d.segment.sam2 import load_video_predictor

    path = tmp_path / "pickled.pt"
    torch.save({"model": {"x": torch.zeros(1)}, "extra": _NotAWeight()}, path)
    with pytest.raises(InputError, match="weights-only"):
        load_video_predictor(checkpoint=path, model_config=sam2_env["config"])


def test_bad_model_config(sam2_env, tmp_path):
    from vessel4d.segment.sam2 import load_video_predictor

    with pytest.raises(InputError) as info:
        load_video_predictor(checkpoint=sam2_env["checkpoints"][0],
                             model_config="configs/sam2.1/no_such_model.yaml")
    assert "no_such_model.yaml" in str(info.value) and TINY in str(info.value)
    broken = tmp_path / "broken.yaml"
    broken.write_text("model:\n  _target_: sam2.modeling.sam2_base.NoSuchClass\n")
    with pytest.raises(InputError, match="not a usable SAM2 model config"):
        load_video_predictor(checkpoint=sam2_env["checkpoints"][0], model_config=broken)


def test_device_errors(sam2_env, frames):
    torch = sam2_env["torch"]
    from vessel4d.segment.sam2 import resolve_device, sam2_video_masks

    assert resolve_device("cpu") == torch.device("cpu")
    with pytest.raises(InputError, match="expected 'cpu', 'cuda'"):
        resolve_device("gpu0")
    with pytest.raises(InputError, match="'cpu' or 'cuda"):
        resolve_device("meta")
    if not torch.cuda.is_available():
        with pytest.raises(InputError, match="CUDA is not available"):
            sam2_video_masks(frames, PROMPTS, checkpoint=sam2_env["checkpoints"][0],
                             model_config=sam2_env["config"], device="cuda", progress=False)


@pytest.mark.gpu
def test_cuda_matches_cpu(sam2_env, frames, reference):
    torch = sam2_env["torch"]
    if not torch.cuda.is_available():
        pytest.skip("no CUDA device")
    from vessel4d.segment.sam2 import sam2_video_masks

    masks = sam2_video_masks(frames, PROMPTS, checkpoint=sam2_env["checkpoints"][0],
                             model_config=sam2_env["config"], device="cuda", progress=False)
    _, logits = reference
    confident = np.abs(logits) > 1e-2  # GPU float arithmetic differs slightly
    np.testing.assert_array_equal(masks[confident], (logits > 0)[confident])


def test_bad_frames_and_prompts_fail_before_loading(tmp_path, frames):
    # No model is built for these, so they need no sam2 (the checkpoint does not exist).
    from vessel4d.segment.sam2 import sam2_video_masks

    kwargs = dict(checkpoint=tmp_path / "never_read.pt", model_config=TINY, progress=False)
    cases = [
        (frames.astype(np.float32), PROMPTS, "uint8"),
        (frames[..., 0], PROMPTS, r"\(T, H, W, 3\)"),
        (frames, [], "at least one prompt"),
        (frames, [_prompt(3, [[10, 10]], [1])],
         r"prompt for frame 3, object 1: frame must be in 0\.\.2"),
        (frames, [_prompt(0, [[W + 1, 10]], [1])], "outside the 96x72 px view"),
        (frames, [_prompt(0, [[10, 10]], [1], box=[0, 0, 10, H + 1])], "outside"),
        (frames, [_prompt(0, [[10, H - 0.4]], [1])], "outside"),
        (frames, [_prompt(0, [[10, 10]], [1]), _prompt(0, [[20, 10]], [1])], "given twice"),
        (frames, [{"frame": 0}], "expected a vessel4d.io.prompts.Prompt"),
    ]
    for video, prompts, pattern in cases:
        with pytest.raises(InputError, match=pattern):
            sam2_video_masks(video, prompts, **kwargs)
    # In the view: edge pixel centres (+ half a pixel) and a box on the image border.
    # These pass validation and fail only later, at the absent checkpoint.
    edge = [_prompt(0, [[-0.5, H - 0.5], [W - 1, 0]], [1, 0], box=[0, 0, W, H])]
    with pytest.raises((InputError, ModuleNotFoundError), match="not found|install"):
        sam2_video_masks(frames, edge, **kwargs)


def test_jpeg_folder_is_nearly_lossless(tmp_path, frames):
    """The frames init_state decodes differ from ours by JPEG quantisation only."""
    from PIL import Image

    from vessel4d.segment.sam2 import _write_jpeg_folder

    _write_jpeg_folder(frames, tmp_path, progress=False)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["000000.jpg", "000001.jpg",
                                                           "000002.jpg"]
    for t, image in enumerate(frames):
        decoded = np.asarray(Image.open(tmp_path / f"{t:06d}.jpg").convert("RGB"))
        error = np.abs(decoded.astype(int) - image.astype(int))
        # Quality 100 without chroma subsampling: a few grey levels at most (a default
        # quality-75 4:2:0 JPEG of these frames is off by tens of levels at the bar edges).
        assert error.max() <= 6 and error.mean() < 1.0


def test_import_without_torch_and_sam2():
    """vessel4d.segment.sam2 imports without torch; using it names the install line."""
    code = (
        "import sys\n"
        "sys.modules['torch'] = None\n"
        "sys.modules['sam2'] = None\n"
        "import numpy as np\n"
        "import vessel4d.segment, vessel4d.segment.sam2 as backend\n"
        "try:\n"
        "    backend.resolve_device('cpu')\n"
        "except ModuleNotFoundError as exc:\n"
        "    print(exc)\n"
    )
    env = dict(os.environ)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         env=env, check=True)
    assert "pip install -c constraints.txt --build-constraint constraints.txt" in out.stdout
    assert '".[sam2]"' in out.stdout


def test_segment_stage_with_the_sam2_backend(sam2_env, frames, reference, tmp_path):
    """segment_frames(backend="sam2"): frames.h5 + prompt file -> masks.h5 per view."""
    from vessel4d.io import read_artifact, write_artifact
    from vessel4d.io.prompts import write_prompts
    from vessel4d.segment import segment_frames

    names = ["camA", "camB"]
    views = np.stack([frames, frames[:, :, ::-1]])          # camB sees the mirror image
    write_artifact(tmp_path / "frames.h5", "frames", {
        "images": views, "time_s": np.arange(T) / 20.0, "view_names": names,
        "source_frame": np.tile(np.arange(T), (2, 1)),
        "sync/offset_frames": np.zeros(2, int), "sync/event_frame": np.full(2, -1)},
        attrs={"source_layout": "images", "fps": 20.0, "source_fps": 20.0, "synced": False})
    mirrored = [_prompt(p.frame, [[W - 1 - x, y] for x, y in p.points], p.labels)
                for p in PROMPTS]
    write_prompts(tmp_path / "prompts.yaml", {"camA": PROMPTS, "camB": mirrored})
    segment_frames(tmp_path / "frames.h5", tmp_path / "masks.h5", backend="sam2",
                   checkpoint=sam2_env["checkpoints"][0], model_config=sam2_env["config"],
                   prompts=tmp_path / "prompts.yaml", progress=False)
    masks = read_artifact(tmp_path / "masks.h5", "masks")
    assert masks.attrs["backend"] == "sam2"
    np.testing.assert_array_equal(masks["masks"][0], reference[1] > 0.0)
    np.testing.assert_allclose(masks["coverage"][0], (reference[1] > 0).mean(axis=(1, 2)))
    assert masks["masks"].shape == (2, T, H, W)
    with pytest.raises(InputError, match="no prompts for camera"):
        write_prompts(tmp_path / "one.yaml", {"camA": PROMPTS})
        segment_frames(tmp_path / "frames.h5", tmp_path / "m2.h5", backend="sam2",
                       checkpoint=sam2_env["checkpoints"][0], model_config=sam2_env["config"],
                       prompts=tmp_path / "one.yaml", progress=False)
    assert not (tmp_path / "m2.h5").exists()
