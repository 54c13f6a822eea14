"""Options and argument types shared by several commands (pdcmap/cli/_common_args.py)."""

from __future__ import annotations

import argparse

import pytest

from pdcmap import cli
from pdcmap.cli._common_args import frame_range, integer, named_path, real, size_type, split_size


def test_size_type_reads_and_checks_sizes():
    size = size_type("320x240", minimum=16)
    assert size("64X48") == (64, 48) and split_size("640x480") == (640, 480)
    with pytest.raises(argparse.ArgumentTypeError, match="look like 320x240"):
        size("64x")
    with pytest.raises(argparse.ArgumentTypeError, match="at least 16x16"):
        size("15x100")
    with pytest.raises(ValueError):
        split_size("1x2x3")


def test_frame_range_reads_counts_and_ranges():
    assert frame_range("12") == (0, 12) and frame_range("3:9") == (3, 9)
    assert frame_range("5:") == (5, None) and frame_range(":4") == (0, 4)
    for text in ("0", "4:4", "5:2", "-1:3"):
        with pytest.raises(argparse.ArgumentTypeError, match="hold no frame"):
            frame_range(text)
    for text in ("a:b", "1.5", "1:2:3"):
        with pytest.raises(argparse.ArgumentTypeError, match="look like"):
            frame_range(text)


def test_named_path_reads_name_and_path():
    assert named_path("laplace=runs/a=b/model.pt") == ("laplace", "runs/a=b/model.pt")
    for bad in ("runs/model.pt", "=runs/model.pt", "laplace="):
        with pytest.raises(argparse.ArgumentTypeError, match="NAME=PATH"):
            named_path(bad)


def test_number_types_refuse_values_out_of_range():
    count = integer(at_least=1, at_most=1000)
    assert count("7") == 7
    for text, problem in (("0", "at least 1"), ("-3", "at least 1"), ("1001", "at most 1,000"),
                          ("2.5", "whole number"), ("many", "whole number")):
        with pytest.raises(argparse.ArgumentTypeError, match=problem):
            count(text)
    length = real(above=0.0, at_most=100.0)
    assert length("0.25") == 0.25
    for text, problem in (("0", "greater than 0"), ("-1", "greater than 0"), ("nan", "finite"),
                          ("inf", "finite"), ("-inf", "finite"), ("1e3", "at most 100"), ("x", "a number")):
        with pytest.raises(argparse.ArgumentTypeError, match=problem):
            length(text)
    assert real(at_least=0.0)("0") == 0.0


def test_commands_share_the_options_with_their_defaults():
    parser = cli.build_parser()
    args = parser.parse_args(["make-dataset", "out"])
    assert args.size == (320, 240) and args.no_progress is False
    assert parser.parse_args(["synth", "--scene", "bedroom", "--out", "o", "--size", "32x24"]).size == (32, 24)
    for argv in (["complete", "s", "--out", "o"], ["export-onnx", "--out", "f.onnx"]):
        assert parser.parse_args(argv).checkpoint is None
    for command in ("map", "view"):
        args = parser.parse_args([command, "seq", "--out", "o"] if command == "map" else [command, "seq"])
        assert (args.strategy, args.preset, args.free_only_factor, args.completion) == ("RC", "interiornet", 2.0, None)
    assert parser.parse_args(["discover", "seq", "--out", "o"]).preset == "tum"
    with pytest.raises(SystemExit):
        parser.parse_args(["make-dataset", "out", "--size", "8x8"])


def test_fusion_options_build_the_fusion_config():
    from pdcmap.cli._mapping_args import fusion_config_from_args

    parser = cli.build_parser()
    default = fusion_config_from_args(parser.parse_args(["map", "seq", "--out", "o"]))
    assert (default.free_only_factor, default.free_only_margin_sigmas, default.stop_at_known_surfaces) == (2.0, 1.0, True)
    paper = fusion_config_from_args(parser.parse_args(
        ["evaluate", "seq", "--out", "o", "--free-only-margin", "0", "--no-stop-at-surfaces", "--free-only-factor", "0"]))
    assert paper.free_only_margin_sigmas == 0.0 and paper.stop_at_known_surfaces is False
    assert not paper.free_only_enabled
