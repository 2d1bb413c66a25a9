"""The registries of named parts: built-ins by decorator, plug-ins by entry point (a real
dist-info on sys.path, read by importlib.metadata), unknown names refused with the list."""

from __future__ import annotations

import sys
import textwrap

import pytest

from softarm_cli.errors import ConfigError
from softarm_cli.registry import Registry


def test_a_registered_part_is_found_by_name_and_an_unknown_one_lists_the_names():
    reg = Registry("widget", "softarm.test-widgets-none")
    reg.register("b")(int)
    reg.register("a")(str)
    assert reg.get("a") is str and reg.names() == ["a", "b"] and reg.origin("b") == "built-in"
    with pytest.raises(ConfigError, match=r"^widget\.kind = 'c': no such widget; installed: a, b$"):
        reg.get("c", key="widget.kind")
    with pytest.raises(ValueError, match="registered twice"):
        reg.register("a")(float)


def test_an_entry_point_adds_a_part(tmp_path, monkeypatch):
    pkg = tmp_path / "softarm_widget_plugin.py"
    pkg.write_text("class Gizmo:\n    pass\n")
    dist = tmp_path / "softarm_widget_plugin-0.1.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: softarm-widget-plugin\n"
                                   "Version: 0.1\n")
    (dist / "entry_points.txt").write_text(textwrap.dedent("""\
        [softarm.test-widgets]
        gizmo = softarm_widget_plugin:Gizmo
        broken = softarm_widget_plugin:Missing
        """))
    monkeypatch.syspath_prepend(str(tmp_path))
    reg = Registry("widget", "softarm.test-widgets")
    with pytest.raises(ConfigError, match=r"'broken' of the installed package "
                                          r"softarm-widget-plugin does not load"):
        reg.names()
    (dist / "entry_points.txt").write_text("[softarm.test-widgets]\n"
                                           "gizmo = softarm_widget_plugin:Gizmo\n")
    reg = Registry("widget", "softarm.test-widgets")
    assert reg.names() == ["gizmo"]
    assert reg.get("gizmo").__name__ == "Gizmo"
    assert reg.origin("gizmo") == "softarm-widget-plugin"
    sys.modules.pop("softarm_widget_plugin", None)
