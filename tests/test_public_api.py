"""The package's face: the names the README's example uses, loaded on first use."""

import subprocess
import sys

import salientvo


def test_every_exported_name_resolves_to_its_definition():
    from salientvo.geometry.trajectory import Trajectory
    from salientvo.vo.factory import build_odometry

    for name in salientvo.__all__:
        assert getattr(salientvo, name) is not None, name
    assert salientvo.Trajectory is Trajectory
    assert salientvo.build_odometry is build_odometry
    assert set(salientvo.__all__) <= set(dir(salientvo))


def test_an_unknown_name_is_an_attribute_error():
    try:
        salientvo.no_such_thing  # noqa: B018
    except AttributeError as exc:
        assert "no_such_thing" in str(exc)
    else:
        raise AssertionError("no AttributeError")


def test_importing_the_package_loads_no_torch():
    code = "import sys, salientvo; print('torch' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"
