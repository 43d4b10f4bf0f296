"""One source for each default: the settings dataclasses, the config, the CLI and the
stage functions agree."""

from __future__ import annotations

import argparse
import dataclasses
import inspect

import pytest
import yaml

from conftest import REPO
from vessel4d.settings import (CONFIG_SECTIONS, add_arguments, config_defaults, defaults,
                               from_arguments, section_class)
from vessel4d.study import load_config, validate_config

# Stage and array functions whose keyword defaults must be the dataclass's.
FUNCTIONS = {
    "calibration": ["vessel4d.calibrate.stage:calibrate_session",
                    "vessel4d.calibrate.stage:calibrate_views"],
    "filter": ["vessel4d.graph.filtering:filter_primitives",
               "vessel4d.stages.graph:cluster_trajectories"],
    "cluster": ["vessel4d.graph.clustering:cluster_primitives",
                "vessel4d.graph.clustering:dbscan_within_groups",
                "vessel4d.graph.clustering:kmeans_color_groups",
                "vessel4d.stages.graph:cluster_trajectories"],
    "graph": ["vessel4d.graph.delaunay:prune_edges", "vessel4d.graph.delaunay:delaunay_edges",
              "vessel4d.stages.graph:build_graph"],
    "coherence": ["vessel4d.graph.coherence:spatial_coherence_filter",
                  "vessel4d.stages.track:track_graph"],
    "stress": ["vessel4d.metrics:neo_hookean_stress", "vessel4d.metrics:shear_modulus",
               "vessel4d.stages.metrics:compute_metrics", "vessel4d.stages.validate:validate_trial"],
    "onset": ["vessel4d.metrics:pullback_onset", "vessel4d.stages.metrics:compute_metrics"],
}


def _function(spec):
    import importlib

    module, _, name = spec.partition(":")
    return getattr(importlib.import_module(module), name)


def test_shipped_config_states_the_dataclass_defaults():
    """config/config.yaml writes every default out (it documents them) and agrees with the
    dataclasses; so do the full copies of it (oracle.yaml)."""
    for name in ("config.yaml", "oracle.yaml"):
        with open(REPO / "config" / name, encoding="utf-8") as fh:
            config = yaml.safe_load(fh)
        for section in CONFIG_SECTIONS:
            assert config[section] == config_defaults(section_class(section)), (name, section)


def test_a_config_without_the_sections_gets_the_dataclass_defaults():
    config = load_config(workdir=REPO)
    for section in CONFIG_SECTIONS:
        del config[section]
    config["coherence"] = {"alpha": 0.3}
    filled = validate_config(config)
    assert filled["coherence"] == dict(defaults(section_class("coherence")), alpha=0.3)
    assert filled["graph"] == {"gamma": 0.25, "min_face_angle_deg": 15.0}
    with pytest.raises(Exception, match="kapa"):
        validate_config(dict(config, coherence={"kapa": 1.0}))


@pytest.mark.parametrize("section", sorted(CONFIG_SECTIONS))
def test_stage_functions_default_to_the_dataclass(section):
    values = defaults(section_class(section))
    for spec in FUNCTIONS[section]:
        params = inspect.signature(_function(spec)).parameters
        shared = [name for name in values if name in params]
        assert shared, spec
        for name in shared:
            assert params[name].default == values[name], (spec, name)


def test_cli_flags_come_from_the_dataclass():
    from vessel4d.graph.coherence import CoherenceSettings

    parser = argparse.ArgumentParser()
    add_arguments(parser, CoherenceSettings)
    assert from_arguments(parser.parse_args([]), CoherenceSettings) == dataclasses.asdict(
        CoherenceSettings())
    args = parser.parse_args(["--alpha", "0.3", "--no-robust", "--iterations", "2"])
    assert from_arguments(args, CoherenceSettings) == dict(
        dataclasses.asdict(CoherenceSettings()), alpha=0.3, robust=False, iterations=2)
    help_text = " ".join(parser.format_help().split())
    assert "relaxation towards the weighted neighbour mean (default: 0.1)" in help_text
    assert help_text.count("(default: True)") == 1


def test_the_paper_board_is_defined_once():
    import inspect

    from vessel4d.calibrate.board import Board
    from vessel4d.calibrate.stage import calibrate_session
    from vessel4d.cli import build_parser
    from vessel4d.synthetic import render
    from vessel4d.synthetic.generate import SynthesisConfig, board_marker_geometry

    assert (Board.square_mm, Board.inner_corners) == (7.74375, (7, 5))
    assert render.BOARD_SQUARE_MM == SynthesisConfig.square_mm == Board.square_mm
    assert render.BOARD_SQUARES == SynthesisConfig.board_squares == (8, 6)
    params = inspect.signature(calibrate_session).parameters
    assert params["square_mm"].default == Board.square_mm
    assert params["inner_corners"].default == Board.inner_corners
    args = build_parser().parse_args(["calibrate", "--folder", "x", "--out", "y"])
    assert (args.square_mm, args.inner_corners) == (Board.square_mm, Board.inner_corners)
    args = build_parser().parse_args(["calibrate", "--folder", "x", "--out", "y",
                                      "--board", "9x6", "--square-mm", "5"])
    assert (args.square_mm, args.inner_corners) == (5.0, (9, 6))
    config = load_config(workdir=REPO)["calibration"]
    assert config["square_mm"] == Board.square_mm
    assert tuple(config["inner_corners"]) == Board.inner_corners
    # The synthetic board's dot: 4 mm beyond both edges of the squared area, radius 3 mm.
    _, centre, radius = board_marker_geometry("blue")
    np_centre = (-(8 * 7.74375 / 2) - 4.0, -(6 * 7.74375 / 2) - 4.0)
    assert centre == pytest.approx(np_centre) and radius == Board.marker_radius_mm == 3.0


def test_config_schema_states_the_dataclass_choices():
    """Where a field has a fixed set of values, the schema's enum is that set."""
    from vessel4d.study import _schema

    schema = _schema("config.schema.yaml")["properties"]
    checked = 0
    for section in CONFIG_SECTIONS:
        properties = schema[section]["properties"]
        assert set(properties) == set(defaults(section_class(section))), section
        for f in dataclasses.fields(section_class(section)):
            if f.metadata.get("choices"):
                assert properties[f.name]["enum"] == list(f.metadata["choices"]), (section,
                                                                                   f.name)
                checked += 1
    assert checked >= 5


def test_calibration_choices_are_the_solvers():
    from vessel4d.calibrate.board import MARKER_CORNERS
    from vessel4d.calibrate.settings import CalibrationSettings
    from vessel4d.calibrate.solve import _INTRINSICS_MODES, DISTORTION_MODELS

    choices = {f.name: f.metadata["choices"] for f in dataclasses.fields(CalibrationSettings)}
    assert choices["distortion"] == tuple(DISTORTION_MODELS)
    assert choices["intrinsics"] == _INTRINSICS_MODES
    assert choices["marker_corner"] == tuple(MARKER_CORNERS)


def test_a_bad_board_flag_names_the_form(capsys):
    from vessel4d.cli import build_parser

    with pytest.raises(SystemExit):
        build_parser().parse_args(["calibrate", "--folder", "x", "--out", "y", "--board", "7"])
    assert "--board must be INNERxINNER corners such as 7x5, got '7'" in capsys.readouterr().err


def test_a_none_default_needs_a_parser():
    @dataclasses.dataclass(frozen=True)
    class Bad:
        size: float | None = dataclasses.field(default=None, metadata={"help": "x"})

    with pytest.raises(TypeError, match="parse="):
        add_arguments(argparse.ArgumentParser(), Bad)
