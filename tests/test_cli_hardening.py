"""fir-memory's command line under hostile arguments (issue 28, item 4): one ``error:`` line naming what
was wrong and what was expected, exit status 2, before any work (nothing here fits or collects)."""

from __future__ import annotations

import pytest

from fir_memory.cli import main


def one_error(capsys, argv: list[str]) -> str:
    """Run ``argv``, which must fail with status 2 and exactly one ``error:`` line; return that line."""
    try:
        code = main(argv)
    except SystemExit as stopped:  # argparse's own refusals
        code = stopped.code
    err = capsys.readouterr().err
    assert code == 2, err
    lines = [line for line in err.splitlines() if "error:" in line]
    assert len(lines) == 1 and "Traceback" not in err, err
    assert lines[0].startswith(f"fir-memory {argv[0]}: error: ")
    return lines[0]


@pytest.mark.parametrize(
    "env, said",
    [
        ("NotAnEnv-v0", "'NotAnEnv-v0' is not a registered environment"),
        ("CartPole-v1", "'CartPole-v1' is not a MiniGrid environment"),
    ],
)
def test_score_refuses_an_environment_that_is_not_minigrid(tmp_path, env, said, capsys):
    line = one_error(capsys, ["score", str(tmp_path / "no.safetensors"), env])
    assert said in line and "expected a MiniGrid environment id" in line


@pytest.mark.parametrize("envs", [",", " , ", "MiniGrid-LavaGapS7-v0,CartPole-v1"])
def test_compare_refuses_empty_or_foreign_environment_lists(envs, capsys):
    line = one_error(capsys, ["compare", "--envs", envs, "--backends", "knn"])
    assert "--envs" in line


@pytest.mark.parametrize("threshold", ["nan", "-inf", "1.5", "-0.1"])
def test_score_refuses_a_threshold_that_is_not_a_fear_level(tmp_path, threshold, capsys):
    argv = ["score", str(tmp_path / "no.safetensors"), "MiniGrid-DistShift1-v0", f"--threshold={threshold}"]
    assert "--threshold takes a fear level in [0, 1]" in one_error(capsys, argv)


@pytest.mark.parametrize("command", ["score", "compare"])
def test_one_observation_is_refused_rather_than_scored_as_nan(tmp_path, command, capsys):
    argv = (
        ["score", str(tmp_path / "no.safetensors"), "MiniGrid-DistShift1-v0", "--n", "1"]
        if command == "score"
        else ["compare", "--backends", "knn", "--n", "1"]
    )
    assert "--n takes at least 2 observations (one of each class), got 1" in one_error(capsys, argv)


@pytest.mark.parametrize("seed", ["99999999999999999999999", "4294967296", "-1", "1.5", "\u0663"])
@pytest.mark.parametrize(
    "argv",
    [
        ["fit", "knn", "data.npz", "-o", "out.safetensors", "--seed"],
        ["fit", "knn", "data.npz", "-o", "out.safetensors", "--heldout-seed"],
        ["collect", "out.npz", "--seed"],
        ["score", "x.safetensors", "MiniGrid-DistShift1-v0", "--seed"],
        ["compare", "--seed"],
    ],
)
def test_seeds_outside_0_to_2_to_the_32_are_refused(argv, seed, capsys):
    line = one_error(capsys, [*argv[:-1], f"{argv[-1]}={seed}"])
    assert "a seed is a whole number in [0, 2**32)" in line and repr(seed) in line


def test_the_largest_seed_is_accepted():
    from fir_memory.cli import build_parser

    args = build_parser().parse_args(["collect", "out.npz", "--seed", str(2**32 - 1)])
    assert args.seed == 2**32 - 1
