"""The registry under hostile plugins (issue 28, items 4 and 6): a plugin's own KeyboardInterrupt or other
BaseException at import is reported like any failing plugin, a real Ctrl-C still stops, and entry-point
names that no spec can name are reported rather than listed."""

from __future__ import annotations

import signal

import pytest

from fir_memory import BackendImportError, UnknownBackendError, create, list_backends
from fir_memory.cli import main
from fir_memory.registry import NAME_RULE, backend_class, invalid_entry_points

from .test_registry import install_fake_plugin


@pytest.fixture
def plugin_root(tmp_path, monkeypatch):
    monkeypatch.syspath_prepend(str(tmp_path))
    return tmp_path


@pytest.mark.parametrize(
    "source, raised",
    [
        ("raise KeyboardInterrupt('pressed by the plugin')\n", "KeyboardInterrupt: pressed by the plugin"),
        ("class Boom(BaseException):\n    pass\nraise Boom('odd')\n", "Boom: odd"),
        ("raise GeneratorExit('closed')\n", "GeneratorExit: closed"),
    ],
)
def test_a_plugin_raising_a_base_exception_at_import_is_a_failing_plugin(plugin_root, source, raised):
    install_fake_plugin(plugin_root, "fir-memory-rude", "rude", source=source)
    with pytest.raises(BackendImportError, match=f"'rude' from distribution fir-memory-rude.*{raised}"):
        create("rude")
    assert create("knn").name == "knn"


def test_a_real_ctrl_c_during_a_plugin_import_still_stops(plugin_root):
    source = "import os, signal, time\nos.kill(os.getpid(), signal.SIGINT)\ntime.sleep(5)\n"
    install_fake_plugin(plugin_root, "fir-memory-slow", "slow", source=source)
    # Python's own Ctrl-C handler: a process started in the background (`&`) inherits SIGINT ignored
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        with pytest.raises(KeyboardInterrupt):
            create("slow")
    finally:
        signal.signal(signal.SIGINT, previous)


def test_the_cli_reports_a_plugin_interrupt_as_one_error(plugin_root, capsys):
    install_fake_plugin(plugin_root, "fir-memory-rude", "rude", source="raise KeyboardInterrupt\n")
    assert main(["backends", "--check"]) == 1
    out = capsys.readouterr().out
    assert any(line.startswith("rude ") and "KeyboardInterrupt" in line for line in out.splitlines())


def test_an_entry_point_name_no_spec_can_name_is_reported_not_listed(plugin_root, capsys):
    install_fake_plugin(plugin_root, "fir-memory-bracket", "bracket[x]")
    assert "bracket[x]" not in {info.name for info in list_backends()}
    assert [(info.name, info.distribution) for info in invalid_entry_points()] == [
        ("bracket[x]", "fir-memory-bracket")
    ]
    with pytest.raises(UnknownBackendError, match=r"'bracket\[x\]' of distribution fir-memory-bracket"):
        backend_class("bracket[x]")
    assert main(["backends"]) == 0
    printed = capsys.readouterr()
    assert "bracket" not in printed.out
    assert "ignored the entry point 'bracket[x]' of distribution fir-memory-bracket" in printed.err
    assert NAME_RULE in printed.err
    assert main(["backends", "--check"]) == 1


@pytest.mark.parametrize("name", ["Knn2", "my-mem", "a_b"])
def test_names_a_spec_can_name_are_listed(plugin_root, name):
    install_fake_plugin(plugin_root, f"fir-memory-{name.lower()}", name)
    assert name in {info.name for info in list_backends()}
    assert create(name).fear_of is not None
