"""``sensor maf build`` and ``sensor burn build`` pass the right training settings (the
networks themselves are trained in tests/sensors)."""

from __future__ import annotations

from importlib import resources

import pytest

from enginecal.cli import main

DATA = resources.files("enginecal.sensors") / "data"


class _Captured(Exception):
    pass


def _capture(monkeypatch, module, name):
    seen = {}

    def fake(runs, **kw):
        seen.update(kw)
        raise _Captured

    monkeypatch.setattr(f"enginecal.sensors.{module}.{name}", fake)
    return seen


@pytest.mark.parametrize(("extra", "epochs", "members"), [
    ([], 300, None),                         # one network: the LM default
    (["--cascade"], 1000, 4),                # the bundled sensor's CASCADE_SETTINGS
    (["--cascade", "--epochs", "50"], 50, 4),
])
def test_burn_build_settings(tmp_path, monkeypatch, extra, epochs, members):
    seen = _capture(monkeypatch, "burn", "build_burn_sensor")
    with pytest.raises(_Captured):
        main(["sensor", "burn", "build", "--store", str(DATA / "burn_runs.parquet"),
              "--out", str(tmp_path / "b.json"), *extra])
    assert seen["max_epochs"] == epochs
    assert seen.get("state_members") == members


def test_maf_build_default_epochs(tmp_path, monkeypatch):
    seen = _capture(monkeypatch, "maf", "build_maf_sensor")
    with pytest.raises(_Captured):
        main(["sensor", "maf", "build", "--store", str(DATA / "maf_reference_runs.parquet"),
              "--out", str(tmp_path / "m.json")])
    assert seen["max_epochs"] == 300
