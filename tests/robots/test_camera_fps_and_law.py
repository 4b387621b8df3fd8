"""Cameras with a frame rate (held between renders) and the rover's turning_circle law."""

import numpy as np
import pytest

mujoco = pytest.importorskip("mujoco")

import nspec  # noqa: E402
from nspec import expr  # noqa: E402
from nspec.robots import loop  # noqa: E402
from nspec.robots.binding import frame_index  # noqa: E402
from nspec.robots.world import World  # noqa: E402
from nspec.robots.rover import GATE_WIDTH, TURNING_CIRCLE, IdealRover, circle_gate, ideal_law  # noqa: E402

from .test_robots import ROVER, SPEC, write  # noqa: E402

pytestmark = pytest.mark.mujoco


# --------------------------------------------------------------------------- fps


def _codes(path):
    from nspec import robots

    loaded = nspec.load(path)
    return [(d.code, d.loc.line if d.loc else None, d.path) for d in robots.check(loaded)]


@pytest.mark.parametrize("fps", ["0", "-30", "1000.5", "2000"])
def test_fps_outside_0_to_1_over_dt_is_ns260_at_its_line(tmp_path, fps):
    path = write(tmp_path, SPEC.replace("size: [8, 8]}", f"size: [8, 8], fps: {fps}}}"))
    with pytest.raises(nspec.NSpecError) as e:
        nspec.load(path)
    (d,) = e.value.diagnostics
    assert d.code == "NS260" and d.loc.line == 9 and d.path == "robot.sensors.view.fps"
    assert "(0, 1000] Hz" in d.message


@pytest.mark.parametrize("fps", ["30", "1000"])
def test_fps_inside_the_range_is_valid(tmp_path, fps):
    path = write(tmp_path, SPEC.replace("size: [8, 8]}", f"size: [8, 8], fps: {fps}}}"))
    assert nspec.load(path).spec.robot.sensors["view"].fps == float(fps)


def test_frames_render_at_the_steps_the_rate_gives_and_hold_between(tmp_path):
    """30 Hz at dt = 1 ms: frame k is rendered at the first step n with n dt 30 >= k (0, 34, 67, 100, ...),
    30 renders in steps 0-999; between renders the reader returns the held frame itself."""
    path = write(tmp_path, SPEC.replace("size: [8, 8]}", "size: [8, 8], fps: 30}"))
    ls = nspec.load(path)
    s = loop.setup(ls.spec.robot, tmp_path / "tiny.xml", ls.spec.dt)
    reader, world = s.bindings.sensors["view"], s.world
    renders = []
    real = world.render
    world.render = lambda cams, size: (renders.append(int(round(world.time / world.dt))), real(cams, size))[1]
    values = []
    for _ in range(1000):
        values.append(reader(world))
        world.step()
    assert len(renders) == 30 and renders[:4] == [0, 34, 67, 100] and renders[-1] == 967
    assert all(values[n] is values[n - 1] for n in range(1, 1000) if n not in renders)
    assert [frame_index(n * 0.001, 0.001, 30.0) for n in (33, 34, 66, 67)] == [0, 1, 1, 2]
    s.reset()  # a reset forgets the held frame: step 0 renders again
    again = reader(world)
    assert renders[-1] == 0 and again is not values[-1]
    world.close()


def test_fresh_renders_whatever_the_rate(tmp_path):
    path = write(tmp_path, SPEC.replace("size: [8, 8]}", "size: [8, 8], fps: 30}"))
    ls = nspec.load(path)
    s = loop.setup(ls.spec.robot, tmp_path / "tiny.xml", ls.spec.dt)
    reader = s.bindings.sensors["view"]
    assert reader.fresh(s.world) is not reader.fresh(s.world)
    np.testing.assert_array_equal(reader.fresh(s.world), reader(s.world))
    s.world.close()


# --------------------------------------------------------------------------- the law


def _spec_steer(spec: str):
    """The steer function a rover spec decodes, as a callable of (q, x, y) rows."""
    loaded = nspec.load(ROVER / spec)
    conn = next(c for c in loaded.spec.connections if c.to == "steer_motor")
    params = {k: float(v) for k, v in loaded.spec.params.items()}
    f = expr.parse(conn.function, {"x"} | set(params))
    return lambda pts: f({"x": pts, **params})


def test_specs_decode_the_law_rover_ideal_runs():
    """rover_nef and rover_full decode rover.py's turning_circle law (rover_ideal's) from (q, 2x, 2y),
    rover_nef_paper the paper's from (q, x, y)."""
    rng = np.random.default_rng(3)
    pts = np.c_[rng.uniform(-0.29, 0.29, 400), rng.uniform(-1.4, 1.4, (400, 2))]  # (q, x, y), metres
    for spec, law, scale in (("rover_nef.yaml", TURNING_CIRCLE, 2.0), ("rover_full.yaml", TURNING_CIRCLE, 2.0),
                             ("rover_nef_paper.yaml", None, 1.0)):
        got = _spec_steer(spec)(pts * [1.0, scale, scale]).ravel()
        gate = [1.0 if law is None else circle_gate(x, y, law, GATE_WIDTH) for _, x, y in pts]
        want = np.asarray(gate) * np.arctan2(-pts[:, 1], pts[:, 2]) - pts[:, 0]
        np.testing.assert_allclose(got, want, atol=1e-12, err_msg=spec)
        for q, x, y in pts[:20]:
            steer, _ = ideal_law(x, y, q, 1.0, 1.0, law)
            assert steer == pytest.approx(np.clip((1.0 if law is None else circle_gate(x, y, law, GATE_WIDTH))
                                                  * np.arctan2(-x, y) - q, -1, 1))


def test_turning_circle_drives_straight_where_full_lock_would_orbit():
    """Full lock about (0.41, -0.14) (radius 0.43 m) never brings a target within d < 0.23 m of that centre
    within the 0.2 m reach: there the law drives straight on; beyond, it is the paper's (saturated) law."""
    cx, cy, _ = TURNING_CIRCLE
    p, paper = IdealRover.Params(law="turning_circle"), IdealRover.Params()
    for dx, dy in ((0.0, 0.0), (-0.1, 0.0), (0.1, 0.0), (0.0, 0.1), (0.0, -0.1)):  # inside the orbit circle
        steer = p.command(cx + dx, cy + dy, 0.0)[0]
        assert abs(steer) < 0.9 and paper.command(cx + dx, cy + dy, 0.0)[0] == -1.0  # the paper's: full lock
    for x, y in ((0.6, 1.2), (1.5, -0.5), (-0.3, 0.8), (0.0, -1.5), (cx + 0.6, cy)):  # targets it reaches
        assert np.sign(p.command(x, y, 0.0)[0]) == np.sign(paper.command(x, y, 0.0)[0])
        assert abs(p.command(x, y, 0.0)[0]) >= 0.5
    assert p.command(-cx, cy, 0.0)[0] == pytest.approx(-p.command(cx, cy, 0.0)[0])  # mirror image
    assert p.command(cx, cy, 0.0)[1] == paper.command(cx, cy, 0.0)[1]  # u_accel is the paper's


def test_full_lock_turning_circle_is_the_laws():
    """rover.xml at full lock (steer ctrl -1) and full drive turns about (0.41, -0.14) in the rover frame,
    radius 0.43 m (a circle fitted to 5 s of the chassis path after 3 s to settle): the law's circle."""
    world = World(mujoco.MjModel.from_xml_path(str(ROVER / "rover.xml")), 0.001, substeps=2)
    m, d = world.model, world.data
    body = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "chassis")
    path = []
    for n in range(8000):
        d.ctrl[:] = (-1.0, 1.0)  # steer, drive
        world.step()
        if n >= 3000 and n % 10 == 0:
            path.append(d.xpos[body][:2].copy())
    xy = np.asarray(path)
    c = np.linalg.lstsq(np.c_[2 * xy, np.ones(len(xy))], (xy ** 2).sum(1), rcond=None)[0]
    radius = float(np.sqrt(c[2] + c[0] ** 2 + c[1] ** 2))
    centre = (d.xmat[body].reshape(3, 3).T @ (np.r_[c[:2], 0.0] - d.xpos[body]))[:2]
    assert radius == pytest.approx(0.43, abs=0.015)
    assert centre == pytest.approx(TURNING_CIRCLE[:2], abs=0.02)  # to the right (steer -1), behind the centre
