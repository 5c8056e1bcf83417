"""The fir-memory command line."""

import json

import pytest

from fir_memory.cli import build_parser, main


@pytest.mark.parametrize("command", [[], ["backends"], ["collect"], ["fit"], ["score"], ["compare"]])
def test_every_command_has_help(command, capsys):
    with pytest.raises(SystemExit) as caught:
        main([*command, "--help"])
    assert caught.value.code == 0
    assert "usage: fir-memory" in capsys.readouterr().out


def test_backends_lists_installed_ones(capsys):
    assert main(["backends"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].split() == ["name", "distribution", "version", "value"]
    assert any(line.split()[:2] == ["knn", "fir-memory-knn"] for line in lines)
    assert any(line.split()[:2] == ["oracle", "fir-memory"] for line in lines)


def test_collect_fit_score_round_trip(tmp_path, capsys):
    data, checkpoint = tmp_path / "phobia.npz", tmp_path / "knn.safetensors"
    assert main(["collect", str(data), "--shots", "32", "--seed", "1"]) == 0
    assert "64 examples (32 avoid, 32 other)" in capsys.readouterr().out
    assert (
        main(
            ["fit", "knn[focus_sigma=1.0]", str(data), "-o", str(checkpoint), "--heldout-seed", "9", "--json"]
        )
        == 0
    )
    report = json.loads(capsys.readouterr().out)
    assert report["backend"] == "knn" and report["shots"] == 32 and report["heldout_size"] == 512
    assert report["heldout_accuracy"] >= 0.95
    assert main(["score", str(checkpoint), "MiniGrid-DistShift1-v0", "--n", "100"]) == 0
    out = capsys.readouterr().out
    balanced = next(line for line in out.splitlines() if line.startswith("balanced accuracy"))
    assert float(balanced.split()[-1]) >= 0.9


def test_errors_are_reported_without_a_traceback(tmp_path, capsys):
    assert main(["fit", "knnn", str(tmp_path / "missing.npz"), "-o", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err
    assert "fit: error: unknown fear-memory backend 'knnn'. Did you mean 'knn'?" in err
    assert main(["score", str(tmp_path / "missing.safetensors"), "MiniGrid-Empty-5x5-v0"]) == 2
    assert "no checkpoint file" in capsys.readouterr().err


def test_compare_tabulates_each_backend(capsys):
    code = main(["compare", "--backends", "oracle,knn[focus_sigma=1.0]", "--envs", "MiniGrid-DistShift1-v0",
                 "--shots", "16", "--heldout-shots", "32", "--n", "60"])  # fmt: skip
    assert code == 0
    rows = {line.split()[0]: line.split() for line in capsys.readouterr().out.splitlines()[2:] if line}
    assert rows["oracle"][1:4] == ["1.000", "1.000", "1.000"]
    assert float(rows["knn[focus_sigma=1.0]"][3]) > 0.9


def test_parser_names_the_commands():
    assert set(build_parser()._subparsers._group_actions[0].choices) == {
        "backends", "collect", "fit", "score", "compare",
    }  # fmt: skip


def test_fit_without_a_heldout_set_uses_all_the_data_unless_told(tmp_path, capsys):
    data, checkpoint = tmp_path / "phobia.npz", tmp_path / "knn.safetensors"
    assert main(["collect", str(data), "--shots", "16", "--seed", "1"]) == 0
    capsys.readouterr()
    assert main(["fit", "knn", str(data), "-o", str(checkpoint), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["shots"] == 16 and report["heldout_size"] == 0 and report["heldout_accuracy"] is None
    assert main(["fit", "knn", str(data), "-o", str(checkpoint), "--holdout", "0.25"]) == 0
    out = capsys.readouterr().out
    assert "shots per class    12" in out and "(n=8)" in out
