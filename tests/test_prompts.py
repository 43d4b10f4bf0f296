"""SAM2 prompt files: parsing, round trip, and one InputError per kind of mistake."""

from __future__ import annotations

import textwrap

import numpy as np
import pytest

from vessel4d.errors import InputError
from vessel4d.io.prompts import Prompt, read_prompts, write_prompts

GOOD = """\
# SAM2 prompts: points in pixels of the (uncropped) view, label 1 = vessel, 0 = background
prompts:
  - camera: cam1
    frame: 40          # re-prompt where the mask flickered
    points: [[500, 420]]
    labels: [1]
  - camera: cam1
    frame: 0
    points: [[512, 400], [530.5, 610]]
    labels: [1, 0]
  - camera: cam2
    frame: 3
    box: [300, 250, 900, 700.25]
    object_id: 2
  - camera: cam2
    frame: 3
    points: [[610, 480]]
    labels: [1]
    box: [600, 470, 620, 490]
"""


def _write(tmp_path, text, name="prompts.yaml"):
    path = tmp_path / name
    path.write_text(textwrap.dedent(text))
    return path


def test_good_file(tmp_path):
    prompts = read_prompts(_write(tmp_path, GOOD))
    assert list(prompts) == ["cam1", "cam2"]
    cam1 = prompts["cam1"]
    assert [p.frame for p in cam1] == [0, 40]  # sorted by frame
    np.testing.assert_array_equal(cam1[0].points, [[512.0, 400.0], [530.5, 610.0]])
    np.testing.assert_array_equal(cam1[0].labels, [1, 0])
    assert cam1[0].points.dtype == np.float64 and cam1[0].labels.dtype == np.int64
    assert cam1[0].box is None and cam1[0].object_id == 1
    by_id = {p.object_id: p for p in prompts["cam2"]}
    assert by_id[2].points.shape == (0, 2) and by_id[2].labels.shape == (0,)
    np.testing.assert_array_equal(by_id[2].box, [300.0, 250.0, 900.0, 700.25])
    np.testing.assert_array_equal(by_id[1].box, [600.0, 470.0, 620.0, 490.0])
    np.testing.assert_array_equal(by_id[1].points, [[610.0, 480.0]])
    assert [p.object_id for p in prompts["cam2"]] == [1, 2]  # same frame: by object id
    with pytest.raises(ValueError):
        cam1[0].points[0, 0] = 1.0  # frozen: arrays are read-only


def test_round_trip(tmp_path):
    prompts = read_prompts(_write(tmp_path, GOOD))
    out = tmp_path / "again.yaml"
    write_prompts(out, prompts)
    assert read_prompts(out) == prompts
    assert out.read_text().startswith("# SAM2 prompts")
    # Written values are the numbers that were read (whole pixels stay integers).
    assert "[512, 400]" in out.read_text() and "530.5" in out.read_text()


def test_prompt_equality_compares_values():
    a = Prompt(frame=1, points=np.array([[1.0, 2.0]]), labels=np.array([1]))
    assert a == Prompt(frame=1, points=np.array([[1.0, 2.0]]), labels=np.array([1]))
    assert a != Prompt(frame=1, points=np.array([[1.0, 2.5]]), labels=np.array([1]))
    assert a != Prompt(frame=1, points=np.array([[1.0, 2.0]]), labels=np.array([1]),
                       box=np.array([0.0, 0.0, 3.0, 3.0]))


ENTRY = "prompts:\n  - camera: cam1\n    frame: 0\n"

BAD = [
    # (file text, expected fragments of the message)
    ("prompts: []\n", ["non-empty list"]),
    ("points: [[1, 2]]\n", ["top-level key 'prompts'"]),
    (ENTRY + "    points: [[1, 2]]\n    labels: [1]\n    colour: red\n",
     ["prompts[0]", "unknown keys ['colour']"]),
    ("prompts:\n  - frame: 0\n    points: [[1, 2]]\n    labels: [1]\n",
     ["prompts[0].camera is missing"]),
    ("prompts:\n  - camera: cam1\n    points: [[1, 2]]\n    labels: [1]\n",
     ["prompts[0].frame is missing"]),
    (ENTRY.replace("frame: 0", "frame: -1") + "    points: [[1, 2]]\n    labels: [1]\n",
     ["prompts[0].frame", ">= 0"]),
    (ENTRY.replace("frame: 0", "frame: 2.5") + "    points: [[1, 2]]\n    labels: [1]\n",
     ["prompts[0].frame", "integer"]),
    (ENTRY.replace("frame: 0", "frame: true") + "    points: [[1, 2]]\n    labels: [1]\n",
     ["prompts[0].frame"]),
    (ENTRY, ["prompts[0]", "needs points (with labels) or a box"]),
    (ENTRY + "    points: [[1, 2], [3, 4]]\n    labels: [1]\n",
     ["prompts[0].labels has 1 entries", "prompts[0].points has 2"]),
    (ENTRY + "    points: [[1, 2]]\n    labels: [2]\n",
     ["prompts[0].labels", "0 (background) or 1 (vessel)"]),
    (ENTRY + "    points: [[1, 2]]\n    labels: [yes]\n", ["prompts[0].labels"]),
    (ENTRY + "    points: [[1, 2]]\n", ["prompts[0].labels is missing"]),
    (ENTRY + "    points: [[1, 2, 3]]\n    labels: [1]\n", ["prompts[0].points", "[x, y]"]),
    (ENTRY + "    points: [[1, .nan]]\n    labels: [1]\n", ["prompts[0].points", "finite"]),
    (ENTRY + "    points: [[1, 2], [3]]\n    labels: [1, 1]\n", ["prompts[0].points"]),
    (ENTRY + "    points: []\n    labels: []\n", ["prompts[0].points", "non-empty"]),
    (ENTRY + "    box: [10, 10, 5, 20]\n", ["prompts[0].box", "x1 > x0"]),
    (ENTRY + "    box: [10, 10, 20]\n", ["prompts[0].box", "[x0, y0, x1, y1]"]),
    (ENTRY + "    box: [0, 0, 5, 5]\n    labels: [1]\n",
     ["prompts[0].labels given without points"]),
    (ENTRY + "    points: [[1, 2]]\n    labels: [1]\n    object_id: 0\n",
     ["prompts[0].object_id", ">= 1"]),
    (ENTRY.replace("camera: cam1", "camera: ''") + "    box: [0, 0, 5, 5]\n",
     ["prompts[0].camera"]),
    (ENTRY + "    box: [0, 0, 5, 5]\n" + "  - camera: cam1\n    frame: 0\n    box: [1, 1, 5, 5]\n",
     ["prompts[1] repeats camera 'cam1', frame 0, object_id 1 of prompts[0]"]),
    ("prompts:\n  - [cam1, 0]\n", ["prompts[0] must be a mapping"]),
    ("prompts: [\n", ["not valid YAML"]),
]


@pytest.mark.parametrize("text, fragments", BAD)
def test_bad_files(tmp_path, text, fragments):
    path = _write(tmp_path, text)
    with pytest.raises(InputError) as info:
        read_prompts(path)
    message = str(info.value)
    assert message.startswith(str(path))
    for fragment in fragments:
        assert fragment in message, (fragment, message)


def test_second_entry_is_named(tmp_path):
    text = ENTRY + "    box: [0, 0, 5, 5]\n" + "  - camera: cam2\n    frame: 1\n    labels: [1]\n" \
        "    points: [[1, 2]]\n    extra: 1\n"
    with pytest.raises(InputError, match=r"prompts\[1\] has unknown keys \['extra'\]"):
        read_prompts(_write(tmp_path, text))


def test_missing_file(tmp_path):
    with pytest.raises(InputError, match="prompt file not found"):
        read_prompts(tmp_path / "nope.yaml")
