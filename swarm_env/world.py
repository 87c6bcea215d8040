"""The pymunk world: robots, obstacles and walls, sub-stepped motion and contact detection.

Robots are dynamic pymunk circles, obstacles and walls static shapes; each shape carries a key
(robots 0..N−1, then obstacles, then walls) so that a contact names its bodies. Every shape is
a *sensor*: the world detects contacts and never resolves them, because a contact disables the
robot (SPEC section 2) and a disabled robot stays where it touched. One controller step of Δt
runs ``n = Δt / physics_dt`` sub-steps of h:

1. **drive** the bodies with the (already saturated) commands u as the robot model says
   (:mod:`swarm_env.robots`): its :class:`~swarm_env.robots.Motion` is the path of straight
   segments and the velocity of every sub-step — ``"ideal"``: every body's velocity is u, so
   x[k+1] = x[k] + Δt·u[k+1] exactly (eq. 12); ``"holonomic"``: a low-level velocity
   controller changes each velocity by at most max_accel·h per sub-step toward u;
2. **step** the pymunk space; its collision handlers (``begin``/``separate`` for robot–robot,
   robot–obstacle and robot–wall) keep the set of *near* pairs — robot shapes are padded by
   the farthest a robot moves in one sub-step, so a pair that touches during a sub-step
   overlaps padded at its end;
3. **resolve contacts exactly** for the near pairs (:mod:`swarm_env.contacts`, the one
   contact implementation): a swept-circle test gives the first time of contact along the
   path; the robot is put back at that contact point and frozen. A moving pair freezes both
   robots; a robot that hits a frozen one freezes itself only.

Nothing tunnels at any commanded speed: commands are saturated to max_speed, the pads cover
the largest sub-step displacement, config validation keeps two robots from closing a contact
distance in one sub-step, and the swept test is exact for straight motion.

**Force models** (:class:`~swarm_env.robots.ForceModel`: ``"mecanum"``, ``"diff_drive"``) swap
step 1 for pymunk's own integration: the robot bodies get the model's mass and moment, and for
every sub-step the world reads the bodies' state (angle, position, velocity, angular velocity),
asks the model for the force and torque of its low-level controller, writes them and steps the
space; Chipmunk moves each body by h·v with the velocity it held during the sub-step, then
updates v and ω from the forces. The path is the positions read back from the bodies at the
sub-step boundaries — straight between them — so steps 2 and 3 stay as they are. Nothing
re-anchors a moving body: after a step the env's positions are pymunk's. Only a robot that
collided is put back at its contact point (heading interpolated on its sub-step) and held at
rest (its model gives it no force).
"""

from __future__ import annotations

import math

import numpy as np
import pymunk
import pymunk.batch as pbatch

from swarm_env import contacts
from swarm_env.config import SwarmConfig
from swarm_env.course import Course
from swarm_env.robots import RobotModel

ROBOT, OBSTACLE, WALL = 1, 2, 3
try:  # Chipmunk's step, behind pymunk's Space.step (see World._fast_step)
    from pymunk._chipmunk import ffi as _cp_ffi
    from pymunk._chipmunk import lib as _cp_lib

    _CP_STEP = _cp_lib.cpSpaceStep if hasattr(pymunk.Space(), "_space") else None
except ImportError:  # pragma: no cover - another pymunk layout
    _CP_STEP = None


class _BatchWriter:
    """Writes a fixed record array into every body of a space (``pymunk.batch``).

    ``pymunk.batch.set_space_bodies`` allocates a C struct and reads an enum on every call;
    the physics mode writes up to ten times a step, so where the pymunk build exposes its
    Chipmunk handles the struct is built once and Chipmunk's body iterator called directly
    (what ``set_space_bodies`` does), else ``set_space_bodies`` itself.
    """

    def __init__(self, space: pymunk.Space, fields: pbatch.BodyFields,
                 records: np.ndarray, read: bool = False) -> None:
        self.space, self.fields, self.read = space, fields, read
        self.buffer = pbatch.Buffer()
        self.buffer.set_float_buf(records.reshape(-1))  # a view: records stay the storage
        self._direct = None
        if _CP_STEP is not None:
            try:
                data = _cp_ffi.new("pmBatchedData *")
                data.fields = fields.value
                data.floatArray = self.buffer._float_arr
                data.intArray = self.buffer._int_arr
                iterator = _cp_ffi.addressof(
                    _cp_lib, "pmSpaceBodyGetIteratorFuncBatched" if read
                    else "pmSpaceBodySetIteratorFuncBatched")
                self._direct = (_cp_lib.cpSpaceEachBody, space._space, iterator, data,
                                self.buffer._float_arr)
            except (AttributeError, TypeError):  # pragma: no cover - another pymunk layout
                self._direct = None

    def __call__(self) -> None:
        if self._direct is None:
            if self.read:
                self.buffer._float_arr.num = 0  # append from the start of the storage
                pbatch.get_space_bodies(self.space, self.fields, self.buffer)
            else:
                pbatch.set_space_bodies(self.space, self.fields, self.buffer)
            return
        each, handle, iterator, data, floats = self._direct
        floats.num = 0  # the iterator reads the records from the start
        each(handle, iterator, data)


class World:
    """The pymunk space of one episode and the robots' state arrays.

    Attributes (NumPy views the env reads, updated by :meth:`advance`):
        positions: (N, 2) robot centres.
        velocities: (N, 2) robot velocities (the command in ``"ideal"`` mode, 0 when frozen).
        active: (N,) False once a robot has collided.
    """

    def __init__(self, config: SwarmConfig, course: Course, model: RobotModel) -> None:
        self.config = config
        self.course = course
        self.model = model
        self.n = config.n_robots
        self.radius = config.robot.radius
        self.substeps = config.episode.substeps
        self.h = config.episode.dt / self.substeps
        self.dt = config.episode.dt
        self._n_active = self.n
        self.pad = model.max_displacement() + 1e-6
        self.positions = np.zeros((self.n, 2))
        self.velocities = np.zeros((self.n, 2))
        self.active = np.ones(self.n, dtype=bool)
        self._obstacles = np.ascontiguousarray(course.obstacles)
        self._walls = np.ascontiguousarray(course.walls)
        self._obstacle_list = [tuple(o) for o in self._obstacles.tolist()]
        self._wall_list = [tuple(w) for w in self._walls.tolist()]
        self._near: set[tuple[int, int]] = set()  # (robot, body key) pairs overlapping padded
        self._touched: set[tuple[int, int]] = set()  # pairs that were near during this step
        self._newly_frozen: list[int] = []
        # pymunk batch buffers: writers export preallocated arrays (filled in place, never
        # resized); the reader owns its own storage. A buffer is never used both ways. Batch
        # records run over the robots in insertion order, then the space's static body (its
        # row stays at rest at the origin, where it is). The robot model fills one velocity
        # record array per sub-step; the writers are made with the space.
        self._pos_fields = pbatch.BodyFields.POSITION
        self._state_out = np.zeros((self.n + 1, 4))
        self._sub_velocity = np.zeros((self.substeps, self.n + 1, 2))
        self._state_writer: _BatchWriter | None = None
        self._vel_writers: list[_BatchWriter] = []
        self._reader = pbatch.Buffer()
        self.space: pymunk.Space | None = None
        self._robot_shapes: list[pymunk.Shape] = []
        self._stepped = False
        self._forced = model.integrates
        if self._forced:  # a force model: pymunk integrates (module docstring)
            # The body state records (STATE_FIELDS columns, the static body last) at every
            # sub-step boundary s are read into _states[s]; two spare rows keep pymunk's array
            # from ever growing (reallocating) into the storage.
            self._states = np.zeros((self.substeps + 1, self.n + 3, 6))
            self._state = self._states[0, : self.n + 1]
            self._forces = np.zeros((self.n + 1, 3))
            self._path = np.zeros((self.substeps + 1, self.n, 2))
            self._angles = np.zeros((self.substeps + 1, self.n))
            self._state_readers: list[_BatchWriter] = []
            self._force_writer: _BatchWriter | None = None

    def reset(self, positions: np.ndarray) -> None:
        """Start an episode with the robots at ``positions`` (at rest, all active).

        The space is built once; at each new episode the robot shapes leave the space and come
        back, so no contact pymunk remembers from the last episode reaches this one (removing
        a shape drops its arbiters), and an episode depends on its start only.
        """
        self.positions[:] = positions
        self.velocities[:] = 0.0
        self.active[:] = True
        self._n_active = self.n
        if self.space is None:
            self._build_space()
        space = self.space
        # Taking the robot shapes out and back in drops every contact pymunk remembers for
        # them (their arbiters), as in a new space; shapes that never stepped remember none.
        if self._stepped:
            space.remove(*self._robot_shapes)  # fires `separate` for their pairs
            space.add(*self._robot_shapes)
        self._near.clear()
        self._touched.clear()
        self._newly_frozen.clear()
        if self._forced:  # at rest, heading 0, no spin
            self._state[:] = 0.0
            self._state[: self.n, 1:3] = self.positions
            self._full_writer()
            self.model.heading[:] = 0.0
        else:
            self._write_state(self.positions, self.velocities)
        self._stepped = False

    def _build_space(self) -> None:
        """The pymunk space: static obstacles and walls, N robot bodies, the handlers."""
        space = pymunk.Space()
        space.iterations = 1
        # Static shapes hang on the space's own static body (so batch reads and writes see the
        # robots only); each shape carries its key.
        ground = space.static_body
        for key, (x, y, r) in enumerate(self._obstacles, start=self.n):
            circle = pymunk.Circle(ground, float(r), (float(x), float(y)))
            space.add(self._shape(circle, OBSTACLE, key))
        for key, (x1, y1, x2, y2) in enumerate(self._walls, start=self.n + len(self._obstacles)):
            seg = pymunk.Segment(ground, (float(x1), float(y1)), (float(x2), float(y2)), 0.0)
            space.add(self._shape(seg, WALL, key))
        self._bodies = []
        self._robot_shapes = []
        mass, moment = (self.model.mass, self.model.moment) if self._forced else (1.0, math.inf)
        for key in range(self.n):
            body = pymunk.Body(mass, moment)
            body.position = (float(self.positions[key, 0]), float(self.positions[key, 1]))
            shape = self._shape(pymunk.Circle(body, self.radius + self.pad), ROBOT, key)
            space.add(body, shape)
            self._bodies.append(body)
            self._robot_shapes.append(shape)
        near, touched = self._near, self._touched

        def begin(arbiter: pymunk.Arbiter, space: pymunk.Space, data: object) -> None:
            a, b = arbiter.shapes
            pair = (a.key, b.key) if a.key < b.key else (b.key, a.key)
            near.add(pair)
            touched.add(pair)

        def separate(arbiter: pymunk.Arbiter, space: pymunk.Space, data: object) -> None:
            a, b = arbiter.shapes
            near.discard((a.key, b.key) if a.key < b.key else (b.key, a.key))

        for other in (ROBOT, OBSTACLE, WALL):
            space.on_collision(ROBOT, other, begin=begin, separate=separate)
        self.space = space
        self._stepped = False
        self._state_writer = _BatchWriter(
            space, pbatch.BodyFields.POSITION | pbatch.BodyFields.VELOCITY, self._state_out)
        self._vel_writers = [_BatchWriter(space, pbatch.BodyFields.VELOCITY, records)
                             for records in self._sub_velocity]
        if self._forced:
            every = (pbatch.BodyFields.ANGLE | pbatch.BodyFields.POSITION
                     | pbatch.BodyFields.VELOCITY | pbatch.BodyFields.ANGULAR_VELOCITY)
            self._full_writer = _BatchWriter(space, every, self._state)
            self._state_readers = [_BatchWriter(space, every, store, read=True)
                                   for store in self._states]
            self._force_writer = _BatchWriter(
                space, pbatch.BodyFields.FORCE | pbatch.BodyFields.TORQUE, self._forces)
        self._reader.clear()
        pbatch.get_space_bodies(space, self._pos_fields, self._reader)
        records = np.frombuffer(self._reader.float_buf(), dtype=np.float64).reshape(-1, 2)
        if len(records) != self.n + 1 or not np.array_equal(records[: self.n], self.positions):
            raise RuntimeError("pymunk's batch records are not the robots in index order")

    @staticmethod
    def _shape(shape: pymunk.Shape, kind: int, key: int) -> pymunk.Shape:
        shape.sensor = True
        shape.collision_type = kind
        shape.key = key
        return shape

    # --- motion --------------------------------------------------------------------------------
    def advance(self, commands: np.ndarray) -> np.ndarray:
        """Move the swarm by one controller step under ``commands`` (N, 2), already saturated.

        Frozen robots ignore their command. Returns the indices of the robots that collided
        during this step.
        """
        n = self.n
        u = commands if self._n_active == n else np.where(self.active[:, None], commands, 0.0)
        if self._forced:
            return self._advance_forced(u)
        start = self.positions
        first_of_episode = not self._stepped
        self._stepped = True
        self._touched.clear()
        self._touched.update(self._near)
        motion = self.model.motion(u, self.velocities, start, self._sub_velocity)
        path, first, final_velocity, changed = motion
        # Re-anchor the bodies on the exact positions (pymunk's sums drift by ~1e-15). The
        # episode's first sub-step goes through pymunk's own bookkeeping (the robot shapes came
        # back in reset), the others straight to Chipmunk, each after writing its velocities
        # where the controller changed them.
        self._write_state(start, first)
        if first_of_episode:
            self.space.step(self.h)
        self._run_substeps(changed, 1 if first_of_episode else 0)
        end = path[-1].copy()
        newly: list[int] = []
        if self._touched:
            self._resolve(path, end)
            newly = list(self._newly_frozen)
        self.positions[:] = end
        if newly:
            self._n_active = int(self.active.sum())
            self.velocities[:] = np.where(self.active[:, None], final_velocity, 0.0)
        else:
            self.velocities[:] = final_velocity
        self._sync_frozen()
        return np.array(sorted(newly), dtype=np.intp)

    def _advance_forced(self, u: np.ndarray) -> np.ndarray:
        """:meth:`advance` for a force model: per sub-step read the bodies, apply the model's
        forces, step pymunk; the path is the bodies' positions at the sub-step boundaries."""
        n, h, space, model = self.n, self.h, self.space, self.model
        first_of_episode = not self._stepped
        self._stepped = True
        self._touched.clear()
        self._touched.update(self._near)
        states, forces, readers = self._states, self._forces, self._state_readers
        write, active = self._force_writer, self.active
        direct = _CP_STEP is not None
        readers[0]()
        for s in range(self.substeps):
            model.forces(u, states[s], active, forces)
            write()
            if direct and not (s == 0 and first_of_episode):
                space._locked = True  # what Space.step sets around Chipmunk's step
                try:
                    _CP_STEP(space._space, h)
                finally:
                    space._locked = False
            else:
                space.step(h)
            readers[s + 1]()
        path, angles = self._path, self._angles
        path[:] = states[:, :n, 1:3]
        angles[:] = states[:, :n, 0]
        final = states[-1, :n]
        end = path[-1].copy()
        newly: list[int] = []
        if self._touched:
            self._resolve(path, end)
            newly = list(self._newly_frozen)
        self.positions[:] = end
        self.velocities[:] = final[:, 3:5]
        model.heading[:] = angles[-1]
        if newly:
            self._n_active = int(self.active.sum())
            self.velocities[newly] = 0.0
            for i in newly:
                model.heading[i] = self._contact_heading(i, path, angles)
        self._sync_frozen()
        return np.array(sorted(newly), dtype=np.intp)

    def _contact_heading(self, i: int, path: np.ndarray, angles: np.ndarray) -> float:
        """Robot i's heading at its contact point: linear on the sub-step holding the point
        (pymunk turns a body at constant ω within a sub-step)."""
        point = self.positions[i]
        for s in range(len(path) - 1):
            a, b = path[s, i], path[s + 1, i]
            d = b - a
            length2 = float(d @ d)
            t = 0.0 if length2 == 0.0 else float((point - a) @ d) / length2
            if -1e-9 <= t <= 1.0 + 1e-9 and np.hypot(*(a + t * d - point)) <= 1e-9:
                t = min(max(t, 0.0), 1.0)
                return float(angles[s, i] + t * (angles[s + 1, i] - angles[s, i]))
        return float(angles[-1, i])  # pragma: no cover - the point lies on the path

    def _run_substeps(self, changed: list[bool], begin: int) -> None:
        """Sub-steps ``begin``..n−1: from the second on, write sub-step s's velocities if
        ``changed[s − 1]``; then step.

        Without ``Space.step``'s Python bookkeeping (deferred adds and removes, post-step
        callbacks: this world has none) where the pymunk build exposes Chipmunk's step."""
        h, writers, space = self.h, self._vel_writers, self.space
        direct = _CP_STEP is not None
        handle = space._space if direct else None
        space._locked = direct  # what Space.step sets around Chipmunk's step
        try:
            for s in range(begin, self.substeps):
                if s and changed and changed[s - 1]:
                    writers[s]()
                if direct:
                    _CP_STEP(handle, h)
                else:
                    space.step(h)
        finally:
            space._locked = False

    def _write_state(self, positions: np.ndarray, velocities: np.ndarray) -> None:
        self._state_out[: self.n, :2] = positions
        self._state_out[: self.n, 2:] = velocities
        self._state_writer()

    def body_positions(self) -> np.ndarray:
        """The robots' positions as pymunk holds them (for tests and debugging)."""
        self._reader.clear()
        pbatch.get_space_bodies(self.space, self._pos_fields, self._reader)
        records = np.frombuffer(self._reader.float_buf(), dtype=np.float64).reshape(-1, 2)
        return records[: self.n].copy()

    # --- contacts ------------------------------------------------------------------------------
    def _resolve(self, path: np.ndarray, end: np.ndarray) -> None:
        """Freeze every robot that touches a body during the step, in time order
        (:func:`swarm_env.contacts.resolve_contacts`: compiled on arrays when numba is there,
        else plain Python on lists).

        ``path``: the (segments + 1, N, 2) positions at the sub-step boundaries; ``end`` is
        overwritten with the contact point of each newly frozen robot. The candidates are the
        pairs that came near during the step with a moving robot (a frozen robot and a body
        that does not move cannot meet).
        """
        moving = self.active.tolist()
        pairs = []
        for a, b in sorted(self._touched):
            if moving[a]:
                pairs.append((a, b))
            elif b < self.n and moving[b]:
                pairs.append((b, a))
        if not pairs:
            return
        n = self.n
        if contacts.resolve_kernel is not None:
            order = np.empty(n, dtype=np.intp)
            count = contacts.resolve_kernel(
                path, np.array(pairs, dtype=np.intp), self.active, np.zeros(n, dtype=np.bool_),
                end, self._obstacles, self._walls, n, self.radius, order)
            self._newly_frozen.extend(order[:count].tolist())
            return
        order, points = [0] * n, end.tolist()
        count = contacts.resolve_contacts(path.tolist(), pairs, moving, [False] * n, points,
                                          self._obstacle_list, self._wall_list, n,
                                          self.radius, order)
        if count:
            self.active[:] = moving
            end[:] = points
            self._newly_frozen.extend(order[:count])

    def _sync_frozen(self) -> None:
        """Put newly frozen robots' pymunk bodies at their contact points, at rest."""
        for i in self._newly_frozen:
            body = self._bodies[i]
            body.position = (float(self.positions[i, 0]), float(self.positions[i, 1]))
            body.velocity = (0.0, 0.0)
            if self._forced:
                body.angle = float(self.model.heading[i])
                body.angular_velocity = 0.0
            self.space.reindex_shapes_for_body(body)
        self._newly_frozen.clear()
