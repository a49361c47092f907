"""The public API: ``import enginecal as ec`` gives the engine, the operating point, the
simulation functions, the surrogate and the sensors (issue 11 item 5)."""

import subprocess
import sys

import pytest

import enginecal as ec


@pytest.mark.parametrize("name", sorted(set(ec.__all__) - {"__version__"}))
def test_every_public_name_resolves(name):
    obj = getattr(ec, name)
    assert obj is not None
    assert name in dir(ec)


def test_unknown_name_is_an_attribute_error():
    with pytest.raises(AttributeError, match="no_such_thing"):
        ec.no_such_thing  # noqa: B018


def test_import_is_lazy():
    """``import enginecal`` must not pull in the simulator, numba or matplotlib."""
    code = ("import sys, enginecal; heavy = [m for m in ('numba', 'matplotlib', 'scipy', "
            "'enginecal.sim.engine', 'pyarrow') if m in sys.modules]; print(','.join(heavy))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.strip()
    assert out == ""


def test_api_objects_are_the_module_objects():
    from enginecal.engines.spec import load_engine
    from enginecal.sim.engine import Engine
    from enginecal.sim.operating_point import OperatingPoint
    from enginecal.surrogate.mlp import MLPSurrogate

    assert ec.load_engine is load_engine
    assert ec.Engine is Engine
    assert ec.OperatingPoint is OperatingPoint
    assert ec.MLPSurrogate is MLPSurrogate


def test_simulate_refuses_a_bad_point_before_building_anything():
    with pytest.raises(ValueError, match="rpm"):
        ec.simulate(rpm=90000, throttle_dia_cm=2.0)


def test_simulate_reports_a_bad_point_in_one_line():
    with pytest.raises(ec.EnginecalError) as err:
        ec.simulate(rpm=90000, throttle_dia_cm=2.0)
    assert str(err.value) == "rpm: 90000: must be <= 7000"
