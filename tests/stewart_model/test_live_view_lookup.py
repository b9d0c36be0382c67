"""Tests of stewart.cli.live_view: the physics finds the live view through an entry point,
and says so when none is installed; ``stewart sim``'s view flags are checked first."""

from __future__ import annotations

import pytest

from stewart.cli import live_view
from stewart.cli.app import main
from stewart.exceptions import InputError


def test_a_bad_port_is_refused(params):
    with pytest.raises(InputError, match="--view = 70000"):
        live_view.open_live_view(params, port=70000)


def test_no_provider_is_a_clear_error(params, monkeypatch):
    monkeypatch.setattr(live_view, "entry_points", lambda group: [])
    monkeypatch.setattr(live_view, "_FALLBACK_PROVIDER", "stewart.no_such_module:open")
    with pytest.raises(InputError, match="no installed package offers a live view"):
        live_view.open_live_view(params)


def test_the_entry_point_and_the_fallback_name_the_hil_feed():
    from importlib import import_module
    from importlib.metadata import entry_points

    from stewart.hil.live_feed import open_live_feed

    # an installation from before the entry point has none: the fallback is then used
    assert [ep.value for ep in entry_points(group="stewart.live_view")] in (
        [], [live_view._FALLBACK_PROVIDER])
    module, _, attr = live_view._FALLBACK_PROVIDER.partition(":")
    assert getattr(import_module(module), attr) is open_live_feed


def test_sim_checks_its_view_flags(capsys, tmp_path):
    args = ["sim", "--plate-motion", "beta=0", "--duration", "0.01", "--plot",
            str(tmp_path / "b.png"), "--html", str(tmp_path / "r.html")]
    assert main([*args, "--view", "70000"]) == 2
    assert "--view = 70000" in capsys.readouterr().err
    assert main([*args, "--view", "--view-wait", "-1"]) == 2
    assert "--view-wait" in capsys.readouterr().err
