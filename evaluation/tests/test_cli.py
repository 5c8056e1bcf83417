"""The fir-eval command line."""

import pytest

from fir_eval.cli import main

from .conftest import tiny_cli_args


@pytest.mark.parametrize("command", [[], ["run"], ["report"], ["plot"], ["field"], ["list"]])
def test_every_command_has_help(command, capsys):
    with pytest.raises(SystemExit) as caught:
        main([*command, "--help"])
    assert caught.value.code == 0
    assert "usage: fir-eval" in capsys.readouterr().out


def test_run_report_and_plot(tmp_path, capsys):
    store = str(tmp_path / "r.sqlite")
    code = main(["run", "--backends", "knn[focus_sigma=1.0]", "--envs", "MiniGrid-LavaGapS7-v0",
                 "--workers", "1", "--no-progress", "--store", store, *tiny_cli_args()])  # fmt: skip
    assert code == 0
    printed = capsys.readouterr()
    assert "| knn[focus_sigma=1.0] |" in printed.out and "ran 3, skipped 0" in printed.err
    assert main(["report", "--store", store, "--out", str(tmp_path / "report")]) == 0
    for name in ("report.md", "cells.csv", "summary.csv"):
        assert (tmp_path / "report" / name).stat().st_size > 100
    assert main(["plot", "--store", store, "--out", str(tmp_path / "plots")]) == 0
    assert (tmp_path / "plots" / "accuracy.png").exists()
    assert main(["list", "--store", store]) == 0
    assert "3 cells" in capsys.readouterr().out


def test_field_command_writes_a_png(tmp_path):
    out = tmp_path / "f.png"
    assert main(["field", "--backend", "knn[focus_sigma=1.0]", "--env", "MiniGrid-LavaGapS7-v0",
                 "--shots", "16", "--out", str(out)]) == 0  # fmt: skip
    assert out.stat().st_size > 1000


def test_errors_name_what_was_wrong(tmp_path, capsys):
    assert main(["run", "--backends", "knnn", "--store", str(tmp_path / "r.sqlite")]) == 2
    assert "Did you mean 'knn'?" in capsys.readouterr().err
    assert main(["run", "--set", "fear_mode=dread", "--store", str(tmp_path / "r.sqlite")]) == 2
    assert "EvalConfig.fear_mode" in capsys.readouterr().err
    assert main(["run", "--backends", "knn[k=0]", "--store", str(tmp_path / "r.sqlite")]) == 2
    assert "KNNConfig.k" in capsys.readouterr().err
    assert main(["report", "--store", str(tmp_path / "empty.sqlite")]) == 2
    assert "no results store at" in capsys.readouterr().err
    assert not (tmp_path / "empty.sqlite").exists()
