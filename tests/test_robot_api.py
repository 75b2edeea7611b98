"""The Python surface of nop.Robot: shapes, dtypes, errors, batching."""

from __future__ import annotations

import numpy as np
import pytest

import nop


@pytest.fixture(scope="module")
def robot() -> nop.Robot:
    return nop.Robot.xarm6()


def test_properties(robot):
    assert robot.nq == robot.nv == 6
    assert robot.name == "xarm6"
    assert robot.joint_names == [f"joint{i}" for i in range(1, 7)]
    assert robot.position_limits.shape == (6, 2)
    assert np.all(robot.position_limits[:, 0] < robot.position_limits[:, 1])
    np.testing.assert_array_equal(robot.gravity_vector, [0.0, 0.0, -9.81])
    assert "xarm6" in repr(robot)


def _diverging_loop():
    cfg = nop.Config(kp=4e4, kd=0.0, torque_limit=1e9, max_velocity=50.0, duration=5.0)
    nop.simulate(config=cfg, predictor="none", sampling=nop.Sampling.uniform(0.05))


# Each error class provoked through the public API: (call, class, builtin base, attributes that must be set).
PROVOKED = {
    "bad URDF text": (lambda: nop.Robot.from_urdf_string("<robot"), nop.UrdfError, ValueError, {"source": "<string>"}),
    "missing URDF file": (lambda: nop.Robot.from_urdf("/nonexistent/r.urdf"), nop.UrdfError, ValueError, {"source": "/nonexistent/r.urdf"}),
    "wrong shape": (
        lambda: nop.Robot.xarm6().rnea(np.zeros(6), np.zeros(5), np.zeros(6)),
        nop.ShapeError,
        ValueError,
        {"what": "v", "expected": "(6,) or (N, 6)", "got": "[5]"},
    ),
    "NaN input": (lambda: nop.Robot.xarm6().gravity(np.full(6, np.nan)), nop.InputError, ValueError, {}),
    "bad config": (lambda: nop.simulate(delay=-0.1, duration=0.1), nop.ConfigError, ValueError, {"field": "delay", "value": "-0.1"}),
    "bad sampling": (lambda: nop.Sampling.bounded(0.1, 0.02), nop.ConfigError, ValueError, {"field": "sampling.h_min", "value": "0.1"}),
    "diverging loop": (_diverging_loop, nop.DivergenceError, RuntimeError, {}),
    "missing model file": (lambda: nop.Operator("/nonexistent/m.onnx"), nop.NopIOError, OSError, {"path": "/nonexistent/m.onnx"}),
}


@pytest.mark.parametrize("name", list(PROVOKED))
def test_each_error_is_raised_with_its_class_and_attributes(name):
    call, cls, base, attributes = PROVOKED[name]
    with pytest.raises(cls) as info:
        call()
    err = info.value
    assert type(err) is cls and isinstance(err, nop.NopError) and isinstance(err, base)
    for attr, value in attributes.items():
        assert getattr(err, attr) == value, (attr, getattr(err, attr, None))
    for attr in {
        nop.UrdfError: ("detail",),
        nop.ConfigError: ("expected",),
        nop.DivergenceError: ("time", "step", "detail"),
        nop.NopIOError: ("detail",),
    }.get(cls, ()):
        assert getattr(err, attr), attr
    assert str(err)


@pytest.mark.parametrize("load", [nop.Dataset.load, nop.Config.load], ids=["Dataset.load", "Config.load"])
def test_missing_file_errors_carry_the_path(load):
    with pytest.raises(nop.NopIOError) as info:
        load("/nonexistent/file.npz" if load is nop.Dataset.load else "/nonexistent/file.toml")
    assert info.value.path.startswith("/nonexistent/file")


def test_wrong_length_names_argument_and_shapes(robot):
    with pytest.raises(nop.ShapeError) as info:
        robot.rnea(np.zeros(6), np.zeros(5), np.zeros(6))
    err = info.value
    assert err.what == "v" and err.expected == "(6,) or (N, 6)" and err.got == "[5]"
    assert "v has shape [5], expected (6,) or (N, 6)" in str(err)
    with pytest.raises(nop.ShapeError, match="q has shape"):
        robot.crba(np.zeros((2, 3, 6)))


def test_mismatched_batches(robot):
    with pytest.raises(nop.ShapeError, match="tau"):
        robot.aba(np.zeros((4, 6)), np.zeros((4, 6)), np.zeros((3, 6)))
    with pytest.raises(nop.ShapeError, match="single vector"):
        robot.rnea(np.zeros((4, 6)), np.zeros(6), np.zeros((4, 6)))


def test_dtypes(robot):
    # Integers, float32 and lists are converted; complex and text are refused.
    q = [0, 1, 0, 1, 0, 1]
    ref = robot.gravity(np.asarray(q, dtype=np.float64))
    np.testing.assert_array_equal(robot.gravity(q), ref)
    np.testing.assert_array_equal(robot.gravity(np.asarray(q, dtype=np.int32)), ref)
    assert robot.gravity(np.zeros(6, np.float32)).dtype == np.float64
    with pytest.raises(nop.ShapeError, match="complex"):
        robot.gravity(np.zeros(6, dtype=complex))
    with pytest.raises(nop.ShapeError):
        robot.gravity(["a"] * 6)


def test_non_finite_input_is_refused(robot):
    q = np.zeros((3, 6))
    q[2, 4] = np.nan
    with pytest.raises(nop.InputError, match=r"q\[2, 4\] is NaN"):
        robot.gravity(q)
    with pytest.raises(nop.InputError, match="inf"):
        robot.aba(np.zeros(6), np.full(6, np.inf), np.zeros(6))


def test_non_contiguous_input(robot):
    rng = np.random.default_rng(0)
    big = rng.normal(size=(10, 12))
    q = big[:, ::2]
    assert not q.flags.c_contiguous
    np.testing.assert_array_equal(robot.gravity(q), robot.gravity(np.ascontiguousarray(q)))


def test_large_batch_matches_single_calls(robot):
    rng = np.random.default_rng(1)
    n = 70_000  # more than one Ctrl-C block
    q, v, tau = rng.normal(size=(3, n, 6))
    ddq = robot.aba(q, v, tau)
    assert ddq.shape == (n, 6)
    for k in (0, 12345, n - 1):
        np.testing.assert_array_equal(ddq[k], robot.aba(q[k], v[k], tau[k]))
    np.testing.assert_allclose(robot.rnea(q, v, ddq), tau, atol=1e-8)
    m = robot.crba(q[:5])
    assert m.shape == (5, 6, 6)
    np.testing.assert_array_equal(m, np.swapaxes(m, 1, 2))


def test_urdf_errors(tmp_path):
    with pytest.raises(nop.UrdfError) as info:
        nop.Robot.from_urdf(tmp_path / "missing.urdf")
    assert str(tmp_path / "missing.urdf") in str(info.value)
    bad = tmp_path / "bad.urdf"
    bad.write_text(
        '<robot name="r"><link name="a"/><link name="b"/><joint name="ball" type="spherical">'
        '<parent link="a"/><child link="b"/></joint></robot>'
    )
    with pytest.raises(nop.UrdfError, match="'ball'.*not supported") as info:
        nop.Robot.from_urdf(bad)
    assert info.value.source == str(bad)
    with pytest.raises(nop.UrdfError, match="cannot parse"):
        nop.Robot.from_urdf_string("<robot")


def test_package_data_is_installed():
    from importlib import resources

    text = resources.files("nop").joinpath("data/xarm6.urdf").read_text()
    robot = nop.Robot.from_urdf_string(text)
    q = np.linspace(-1, 1, 6)
    np.testing.assert_array_equal(robot.crba(q), nop.Robot.xarm6().crba(q))


# --- inertias that are not a physical body (issue 27 item 5) ----------------------------------


def _example_robot_data(name: str):
    """A description of example-robot-data (test extra), or None."""
    import importlib.metadata
    from pathlib import Path

    try:
        dist = importlib.metadata.distribution("example-robot-data")
    except importlib.metadata.PackageNotFoundError:
        return None
    return next((Path(str(dist.locate_file(f))) for f in dist.files or [] if str(f).endswith(f"/{name}.urdf")), None)


def _triangle_margins(urdf) -> dict[str, float]:
    """A + B − C of each link's principal moments (numpy's eigenvalues of the URDF's inertia)."""
    import xml.etree.ElementTree as ET

    out = {}
    for link in ET.parse(urdf).getroot().findall("link"):
        i = link.find("inertial/inertia")
        if i is not None:
            g = {k: float(i.get(k, 0)) for k in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")}
            m = np.array([[g["ixx"], g["ixy"], g["ixz"]], [g["ixy"], g["iyy"], g["iyz"]], [g["ixz"], g["iyz"], g["izz"]]])
            a, b, c = np.linalg.eigvalsh(m)
            out[link.get("name")] = a + b - c
    return out


def _warned_margins(robot) -> dict[str, float]:
    import re

    out = {}
    for w in robot.warnings:
        hit = re.match(r"link '([^']+)' inertia violates the triangle inequality .* A \+ B − C = (\S+) kg·m²", w)
        if hit:
            out[hit[1]] = float(hit[2])
    return out


def test_inertias_that_break_the_triangle_inequality_are_named_with_their_margin():
    """The xArm6's link2 and link3 (the paper's parameters, as the vendor's): A + B − C =
    −2.0e-4 and −9.8e-4 kg·m², named in `warnings` and kept."""
    from pathlib import Path

    bundled = Path(nop.__file__).parent / "data" / "xarm6.urdf"
    margins = _triangle_margins(bundled)
    assert {k for k, v in margins.items() if v < 0} == {"link2", "link3"}
    for robot in (nop.Robot.xarm6(), nop.Robot.from_urdf_string(bundled.read_text())):
        warned = _warned_margins(robot)
        assert set(warned) == {"link2", "link3"}, robot.warnings
        for link, margin in warned.items():
            assert abs(margin - margins[link]) <= 1e-3 * abs(margins[link]), (link, margin, margins[link])
        assert abs(warned["link2"] - -2.0e-4) < 1e-5 and abs(warned["link3"] - -9.8e-4) < 1e-5, warned
    with pytest.warns(UserWarning, match="link 'link2' inertia violates the triangle inequality"):
        nop.Robot.from_urdf(bundled)


def test_the_vendors_xarm6_has_the_same_inertia_warnings():
    import warnings

    from conftest import shared_file

    vendor, absent = shared_file("robots/xarm6.urdf")
    if vendor is None:
        pytest.skip(absent)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        assert _warned_margins(nop.Robot.from_urdf(vendor)) == _warned_margins(nop.Robot.xarm6())


def test_a_ur5_has_no_inertia_warnings():
    ur5 = _example_robot_data("ur5_robot")
    if ur5 is None:
        pytest.skip("the example-robot-data package (test extra) is not installed: no UR5 to compare")
    assert min(_triangle_margins(ur5).values()) >= 0
    assert not [w for w in nop.Robot.from_urdf(ur5).warnings if "triangle" in w]


def test_an_inertia_that_is_not_positive_definite_is_refused_saying_what_to_do():
    """romeo_laas_small's LHipPitch_link: a negative eigenvalue is refused, naming the link and the
    eigenvalue, and saying what a user can do (fix the <inertia>; remove the link; weld it)."""
    urdf = """<robot name="r"><link name="base"/>
      <link name="arm"><inertial><mass value="1"/><inertia ixx="0.1" ixy="0.2" ixz="0" iyy="0.1" iyz="0" izz="0.1"/></inertial></link>
      <joint name="j" type="revolute"><parent link="base"/><child link="arm"/><axis xyz="0 0 1"/>
      <limit lower="-1" upper="1" effort="1" velocity="1"/></joint></robot>"""
    with pytest.raises(nop.UrdfError) as e:
        nop.Robot.from_urdf_string(urdf)
    message = str(e.value)
    for part in (
        "link 'arm'",
        "not positive definite: eigenvalue -1.000000e-1 kg·m²",
        "Fix the link's <inertia> in the URDF",
        "lock every joint",
    ):
        assert part in message, message
    romeo = _example_robot_data("romeo_laas_small")
    if romeo is None:
        pytest.skip("the example-robot-data package (test extra) is not installed: no romeo_laas_small")
    with pytest.raises(nop.UrdfError, match=r"link 'LHipPitch_link' .*eigenvalue -2\.\d+e-3 kg·m².*Fix the link's <inertia>"):
        nop.Robot.from_urdf(romeo)
