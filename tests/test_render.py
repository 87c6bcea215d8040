"""Tests of swarm_env.render: frames, colours, determinism, sectors, window, GIF, lazy import."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import swarm_env
from swarm_env.course import Course
from swarm_env.render import HEADER_HEIGHT, Renderer, RenderState, save_gif
from swarm_env.sensors import SectorScanner as Sensor

# Headless: pygame is imported lazily by swarm_env.render, so this still precedes it.
os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("SDL_AUDIODRIVER", "dummy")
pytest.importorskip("pygame")

RADIUS = 0.5
RANGE = 3.0


@pytest.fixture(scope="module")
def course() -> Course:
    return Course.generate()


def make_state(
    course: Course,
    positions: np.ndarray | None = None,
    active: np.ndarray | None = None,
    *,
    sectors: bool = False,
) -> RenderState:
    """Six robots in open space (clear of obstacles), robot 4 collided unless told otherwise."""
    if positions is None:
        positions = np.array(
            [[-1.0, -1.0], [1.0, 1.0], [-1.0, 1.0], [3.0, 0.0], [9.5, 6.0], [15.0, -4.0]]
        )
    if active is None:
        active = np.array([True, True, True, True, False, True])
    readings = None
    if sectors:
        sensor = Sensor(course.obstacles, course.walls, RADIUS, RANGE, 6)
        readings = sensor.sense(positions)
    return RenderState(
        positions=positions,
        active=active,
        global_best=np.array([4.5, -3.0]),
        global_best_index=3,
        step=7,
        fitness=12.5,
        n_collided=int((~np.asarray(active)).sum()),
        sectors=readings,
    )


def pixel(renderer: Renderer, frame: np.ndarray, x: float, y: float) -> np.ndarray:
    col, row = renderer.to_pixel(x, y)
    return frame[row, col].astype(int)


def test_shape_dtype_and_aspect_ratio(course: Course) -> None:
    for width in (1080, 540):
        renderer = Renderer(course, RADIUS, RANGE, width=width)
        frame = renderer.rgb_array(make_state(course))
        assert frame.dtype == np.uint8
        assert frame.shape == (renderer.height, width, 3)
        world_ratio = 2 * course.half_height / (course.x_max - course.x_min)
        picture_ratio = (frame.shape[0] - HEADER_HEIGHT) / width
        assert picture_ratio == pytest.approx(world_ratio, abs=0.02)


def test_robot_colours_operational_vs_collided(course: Course) -> None:
    renderer = Renderer(course, RADIUS, RANGE)
    state = make_state(course)
    frame = renderer.rgb_array(state)
    for i, (x, y) in enumerate(state.positions):
        # The centre and a point half a radius to the side (clear of the collided X).
        for px, py in ((x, y), (x + 0.5 * RADIUS, y)):
            r, g, b = pixel(renderer, frame, px, py)
            if state.active[i]:
                assert b > r + 80 and b > g + 80, (i, (r, g, b))
            else:
                assert r > g + 40 and r > b + 40, (i, (r, g, b))
    # Collided robot 4 is the one red disc; make robot 0 collided and it turns red too.
    active = state.active.copy()
    active[0] = False
    r, g, b = pixel(renderer, renderer.rgb_array(make_state(course, active=active)), -1.25, -1.0)
    assert r > b + 80 and r > g + 80


def test_obstacle_centre_has_obstacle_colour(course: Course) -> None:
    from swarm_env.render import OBSTACLE

    renderer = Renderer(course, RADIUS, RANGE)
    frame = renderer.rgb_array(make_state(course))
    for x, y, _ in course.obstacles[[0, 10, 40, -1]]:
        assert tuple(pixel(renderer, frame, x, y)) == OBSTACLE


def test_walls_and_squares_are_drawn(course: Course) -> None:
    from swarm_env.render import START_FILL, TARGET_FILL, WALL

    renderer = Renderer(course, RADIUS, RANGE)
    frame = renderer.rgb_array(make_state(course))
    assert tuple(pixel(renderer, frame, 30.0, course.half_height)) == WALL
    assert tuple(pixel(renderer, frame, course.x_min, 0.0)) == WALL
    sx, sy = course.source
    assert tuple(pixel(renderer, frame, sx + 1.0, sy + 1.0)) == TARGET_FILL
    cx, cy = course.start_center
    assert tuple(pixel(renderer, frame, cx + 1.5, cy - 0.5)) == START_FILL


def test_deterministic_and_sensitive_to_positions(course: Course) -> None:
    state = make_state(course)
    first = Renderer(course, RADIUS, RANGE).rgb_array(state)
    renderer = Renderer(course, RADIUS, RANGE)
    np.testing.assert_array_equal(renderer.rgb_array(state), first)
    np.testing.assert_array_equal(renderer.rgb_array(state), first)
    moved = state.positions.copy()
    moved[2] += (0.0, -2.0)
    other = renderer.rgb_array(make_state(course, positions=moved))
    assert not np.array_equal(other, first)


def test_sectors_drawn_only_when_enabled(course: Course) -> None:
    with_readings = make_state(course, sectors=True)
    without = make_state(course)
    assert with_readings.sectors is not None and with_readings.sectors.present.any()
    plain = Renderer(course, RADIUS, RANGE, show_sectors=False)
    np.testing.assert_array_equal(plain.rgb_array(with_readings), plain.rgb_array(without))
    shown = Renderer(course, RADIUS, RANGE, show_sectors=True)
    base = shown.rgb_array(without)
    np.testing.assert_array_equal(base, plain.rgb_array(without))
    drawn = shown.rgb_array(with_readings)
    changed = np.any(drawn != base, axis=2)
    assert changed.sum() > 100
    # Nothing changes far from every operational robot (beyond radius + range).
    rows, cols = np.nonzero(changed)
    reach = (RADIUS + RANGE) * shown.scale + 4
    centres = np.array([shown.to_pixel(x, y) for x, y in with_readings.positions])
    operational = centres[with_readings.active]
    dist = np.hypot(cols[:, None] - operational[:, 0], rows[:, None] - operational[:, 1])
    assert (dist.min(axis=1) <= reach).all()
    # The collided robot 4 (alone at (9.5, 6)) gets no sector lines.
    cx, cy = centres[4]
    near = np.hypot(cols - cx, rows - cy) <= reach
    assert not (near & (np.hypot(cols - cx, rows - cy) > RADIUS * shown.scale + 3)).any()


def test_human_under_dummy_driver_and_close_twice(course: Course) -> None:
    renderer = Renderer(course, RADIUS, RANGE, render_fps=1000, width=400)
    state = make_state(course)
    renderer.human(state)
    renderer.human(state)
    renderer.close()
    renderer.close()
    # rgb_array still works after closing, and a new window can be opened again.
    assert renderer.rgb_array(state).shape == (renderer.height, 400, 3)
    renderer.human(state)
    renderer.close()


def test_save_gif_multi_frame_and_empty(course: Course, tmp_path: Path) -> None:
    from PIL import Image

    renderer = Renderer(course, RADIUS, RANGE, width=360)
    state = make_state(course)
    frames = []
    for k in range(3):
        positions = state.positions + (2.0 * k, 0.0)
        frames.append(renderer.rgb_array(make_state(course, positions=positions)))
    path = save_gif(frames, tmp_path / "nested" / "dir" / "run.gif", fps=5)
    assert path.is_file()
    with Image.open(path) as gif:
        assert gif.format == "GIF"
        assert gif.n_frames == 3
        assert gif.size == (360, renderer.height)
        assert gif.info.get("loop") == 0
    with pytest.raises(ValueError):
        save_gif([], tmp_path / "empty.gif")


def test_an_interrupted_save_gif_leaves_the_old_file_whole(tmp_path: Path, monkeypatch) -> None:
    """An interrupt while Pillow writes (a KeyboardInterrupt after the first bytes) leaves
    the earlier GIF as it was and no partial file."""
    from PIL import Image

    frames = [np.zeros((8, 8, 3), dtype=np.uint8), np.full((8, 8, 3), 255, dtype=np.uint8)]
    path = save_gif(frames, tmp_path / "run.gif")
    before = path.read_bytes()

    def interrupted(self, fp, *args, **kwargs):  # noqa: ANN001, ANN002, ANN003, ANN202
        Path(fp).write_bytes(b"GIF89a")
        raise KeyboardInterrupt

    monkeypatch.setattr(Image.Image, "save", interrupted)
    with pytest.raises(KeyboardInterrupt):
        save_gif(frames[::-1], path)
    assert path.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.gif"]


def test_render_state_validates_shapes() -> None:
    with pytest.raises(ValueError):
        RenderState(np.zeros((3, 3)), np.ones(3, bool), np.zeros(2), 0, 0, 0.0, 0)
    with pytest.raises(ValueError):
        RenderState(np.zeros((3, 2)), np.ones(2, bool), np.zeros(2), 0, 0, 0.0, 0)


def test_import_does_not_import_pygame() -> None:
    code = "import swarm_env.render, sys; assert 'pygame' not in sys.modules"
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert result.returncode == 0, result.stderr


def test_missing_pygame_raises_dependency_not_installed() -> None:
    code = (
        "import sys; sys.modules['pygame'] = None\n"
        "import numpy as np\n"
        "from gymnasium.error import DependencyNotInstalled\n"
        "from swarm_env.course import Course\n"
        "from swarm_env.render import Renderer, RenderState\n"
        "r = Renderer(Course.generate(), 0.5, 3.0)\n"
        "s = RenderState(np.zeros((1, 2)), np.ones(1, bool), np.zeros(2), 0, 0, 0.0, 0)\n"
        "try:\n"
        "    r.rgb_array(s)\n"
        "except DependencyNotInstalled as e:\n"
        "    assert 'pygame-ce' in str(e)\n"
        "else:\n"
        "    raise SystemExit('no error')\n"
        "r.close()\n"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert result.returncode == 0, result.stderr + result.stdout


def test_non_finite_global_best_is_not_drawn(course: Course) -> None:
    renderer = Renderer(course, RADIUS, RANGE)
    state = make_state(course)
    unset = RenderState(**{**state.__dict__, "global_best": np.array([np.inf, np.nan])})
    frame = renderer.rgb_array(unset)
    assert not np.array_equal(frame, renderer.rgb_array(state))


def test_a_moving_source_is_drawn_where_it_is():
    env = swarm_env.parallel_env(scenario="moving_source", source_motion="linear",
                                 source_speed=0.1, render_mode="rgb_array", max_steps=300)
    env.reset(seed=0)
    for _ in range(200):
        env.step({a: np.zeros(2) for a in env.agents})
    moved = env.render()
    still = swarm_env.parallel_env(render_mode="rgb_array", max_steps=300)
    still.reset(seed=0)
    for _ in range(200):
        still.step({a: np.zeros(2) for a in still.agents})
    # the moving env differs from the static one only by the source's cross
    assert not np.array_equal(moved, still.render())
    env.close()
    still.close()
