"""The physical world: a pymunk space with static shelves/walls and dynamic robot and human discs.

Bodies are velocity-driven: every control tick the caller sets the velocities of all bodies at
once (``pymunk.batch``, 3-5x faster than per-body attributes), and pymunk integrates them and
resolves contacts with the static map and between humans. Collision categories:

* robot-static, human-static, human-human: solid (pymunk resolves the contact). A velocity
  re-imposed every physics step overrides pymunk's correction, so bodies commanded into a box
  would sink in (``guard_velocities`` removes the inward component first) and two humans
  commanded into each other would overlap; keeping workers apart is the crowd model's job
  (ORCA), and the simulation holds each command for a 0.1 s chunk;
* robot-human: *not* solid. The contact is detected by pymunk (``begin`` callback), reported to
  the caller once per contact, and the bodies pass through each other: humans do not yield and
  squeeze past; the robot reacts by stopping (its recovery is decided above this layer);
* robot-robot: not solid; robot-robot conflicts are resolved by navigation priorities, so two
  robots can never lock each other in a narrow aisle.

This module knows nothing of perception, navigation or the RL API.
"""

from __future__ import annotations

import weakref
from collections.abc import Callable

import numba
import numpy as np
import pymunk
import pymunk.batch
from pymunk._chipmunk_cffi import ffi as _ffi
from pymunk._chipmunk_cffi import lib as _cp

from iknap_env.sim.layout import Layout

__all__ = ["World"]

CAT_STATIC, CAT_ROBOT, CAT_HUMAN = 0b001, 0b010, 0b100
TYPE_ROBOT, TYPE_HUMAN = 1, 2


@numba.njit(cache=True)
def guard_velocities(pos: np.ndarray, vel: np.ndarray, radius: np.ndarray, boxes: np.ndarray,
                     horizon: float) -> None:
    """Limit, in place, each body's velocity component into any static box so that it cannot
    penetrate the box within ``horizon`` seconds.

    pymunk integrates the commanded velocity before it resolves contacts, and commanding a
    velocity every tick overrides its correction, so a fast body driven into a shelf sinks in
    (≈0.35 m at 1.5 m/s). Removing the inward part beforehand keeps every body outside.
    """
    for k in range(pos.shape[0]):
        for b in range(boxes.shape[0]):
            cx = min(max(pos[k, 0], boxes[b, 0]), boxes[b, 2])
            cy = min(max(pos[k, 1], boxes[b, 1]), boxes[b, 3])
            dx, dy = pos[k, 0] - cx, pos[k, 1] - cy
            d = (dx * dx + dy * dy) ** 0.5
            gap = d - radius[k]
            if gap > 0.5 or d < 1e-12:
                continue
            nx, ny = dx / d, dy / d  # outward normal of the box at the closest point
            v_in = -(vel[k, 0] * nx + vel[k, 1] * ny)
            allowed = max(gap - 0.005, 0.0) / horizon
            if v_in > allowed:
                vel[k, 0] += (v_in - allowed) * nx
                vel[k, 1] += (v_in - allowed) * ny


@numba.njit(cache=True)
def _pack_velocities(robot_vel: np.ndarray, human_vel: np.ndarray, pos: np.ndarray,
                     radius: np.ndarray, boxes: np.ndarray, horizon: float, ours: np.ndarray,
                     slot: np.ndarray, records: np.ndarray) -> None:
    """The bodies' velocities (robots, then humans), guarded, into ``records`` (Chipmunk's
    native body order: row ``ours[r]`` is body ``slot[ours[r]]``)."""
    n = robot_vel.shape[0]
    vel = np.empty((n + human_vel.shape[0], 2))
    vel[:n] = robot_vel
    vel[n:] = human_vel
    guard_velocities(pos, vel, radius, boxes, horizon)
    for r in ours:
        records[r, 0] = vel[slot[r], 0]
        records[r, 1] = vel[slot[r], 1]


@numba.njit(cache=True)
def _pack_polar(speed: np.ndarray, cos: np.ndarray, sin: np.ndarray, human_vel: np.ndarray,
                pos: np.ndarray, radius: np.ndarray, boxes: np.ndarray, horizon: float,
                ours: np.ndarray, slot: np.ndarray, records: np.ndarray) -> None:
    """:func:`_pack_velocities` with the robots' velocities ``speed * (cos, sin)``."""
    n = speed.shape[0]
    robot_vel = np.empty((n, 2))
    for i in range(n):
        robot_vel[i, 0] = speed[i] * cos[i]
        robot_vel[i, 1] = speed[i] * sin[i]
    _pack_velocities(robot_vel, human_vel, pos, radius, boxes, horizon, ours, slot, records)


@numba.njit(cache=True)
def _unpack_records(data: np.ndarray, ours: np.ndarray, slot: np.ndarray, pos: np.ndarray,
                    vel: np.ndarray) -> None:
    """Position and velocity rows [k, 4] of Chipmunk's records into ``pos``/``vel`` [n+m, 2]."""
    for r in ours:
        k = slot[r]
        pos[k, 0] = data[r, 0]
        pos[k, 1] = data[r, 1]
        vel[k, 0] = data[r, 2]
        vel[k, 1] = data[r, 3]


def _batched_data(fields: pymunk.batch.BodyFields, buffer: pymunk.batch.Buffer) -> object:
    """The ``pmBatchedData`` that ``pymunk.batch.get/set_space_bodies`` build per call."""
    data = _ffi.new("pmBatchedData *")
    data.fields = fields.value
    data.floatArray = buffer._float_arr
    data.intArray = buffer._int_arr
    return data


def _weak_begin(world: World) -> Callable[[pymunk.Arbiter, pymunk.Space, object], None]:
    ref = weakref.ref(world)

    def begin(arbiter: pymunk.Arbiter, space: pymunk.Space, data: object) -> None:
        w = ref()
        if w is not None:
            w._begin(arbiter, space, data)

    return begin


class World:
    """pymunk space of one episode. Robots are bodies ``0..n-1``, humans ``n..n+m-1``."""

    def __init__(self, layout: Layout, n_robots: int, n_humans: int, robot_radius: float,
                 human_radius: float, dt: float, guard_horizon: float = 0.05):
        self.layout = layout
        self.n, self.m = n_robots, n_humans
        self.dt = dt
        self.guard_horizon = guard_horizon  # [s] the longest time a velocity command is held
        self._radius = np.array([robot_radius] * n_robots + [human_radius] * n_humans)
        self.space = pymunk.Space()
        self.space.gravity = (0.0, 0.0)
        self.space.damping = 1.0
        for box in layout.boxes:
            x0, y0, x1, y1 = (float(v) for v in box)
            corners = [(x0, y0), (x1, y0), (x1, y1), (x0, y1)]
            shape: pymunk.Shape = pymunk.Poly(self.space.static_body, corners)
            shape.filter = pymunk.ShapeFilter(categories=CAT_STATIC)
            shape.friction = 0.0
            shape.elasticity = 0.0
            self.space.add(shape)
        self.bodies: list[pymunk.Body] = []
        self._index: dict[int, int] = {}
        for k in range(n_robots + n_humans):
            robot = k < n_robots
            body = pymunk.Body(1.0, float("inf"))
            shape = pymunk.Circle(body, robot_radius if robot else human_radius)
            shape.collision_type = TYPE_ROBOT if robot else TYPE_HUMAN
            shape.filter = pymunk.ShapeFilter(
                categories=CAT_ROBOT if robot else CAT_HUMAN,
                mask=(CAT_STATIC | CAT_HUMAN) if robot else (CAT_STATIC | CAT_ROBOT | CAT_HUMAN))
            shape.friction = 0.0
            shape.elasticity = 0.0
            self.space.add(body, shape)
            self.bodies.append(body)
            self._index[body.id] = k
        self.contacts: list[tuple[int, int]] = []  # (robot, human) contact begins since last read
        # the space must not hold the World (a reference cycle keeps every finished episode's
        # space alive until the GC runs): the callback reaches it through a weak reference
        # ``process_collision = False`` set in ``begin`` holds until the shapes separate
        # (pymunk 7), so no pre_solve callback is needed to keep the pair a ghost; one cost a
        # Python call per overlapping pair and physics step
        self.space.on_collision(TYPE_ROBOT, TYPE_HUMAN, begin=_weak_begin(self))
        self.pos = np.zeros((n_robots + n_humans, 2))
        self.vel = np.zeros((n_robots + n_humans, 2))
        self._views = (self.pos[:n_robots], self.pos[n_robots:], self.vel[:n_robots],
                       self.vel[n_robots:])
        # pymunk.batch reads and writes records in Chipmunk's native body order, which also
        # visits the static body once static shapes are attached to it: map that order once.
        ids = pymunk.batch.Buffer()
        pymunk.batch.get_space_bodies(self.space, pymunk.batch.BodyFields.BODY_ID, ids)
        native = np.frombuffer(ids.int_buf(), dtype=np.uintp)
        self._n_records = int(native.size)
        self._slot = np.array([self._index.get(int(b), -1) for b in native], dtype=np.int64)
        self._ours = np.nonzero(self._slot >= 0)[0]  # record rows that are our bodies
        if sorted(self._slot[self._ours].tolist()) != list(range(n_robots + n_humans)):
            raise RuntimeError("pymunk.batch body order does not cover every body exactly once")
        self._records = np.zeros((self._n_records, 2))
        # the velocity records Chipmunk reads: a Buffer that exports ``_records`` for the
        # world's lifetime (only ever written in place, never resized)
        self._vel_buf = pymunk.batch.Buffer()
        self._vel_buf.set_float_buf(self._records.reshape(-1))
        # Reads and writes call the iterator pymunk.batch.get/set_space_bodies call, with the
        # pmBatchedData those functions build on every call built once here (their Python
        # part cost more than Chipmunk's iteration). Reads fill ``_read`` through a Buffer
        # that exports it, with room to spare so the float array never grows (a push past an
        # exported buffer's capacity would realloc() memory numpy owns); ``read`` checks the
        # count.
        self._n_floats = 4 * self._n_records  # position and velocity per record
        self._read = np.zeros(self._n_floats + 64)
        self._read_buf = pymunk.batch.Buffer()
        self._read_buf.set_float_buf(self._read)
        self._read_arr = self._read_buf._float_arr
        self._read_rows = self._read[: self._n_floats].reshape(self._n_records, 4)
        fields = pymunk.batch.BodyFields
        self._get_data = _batched_data(fields.POSITION | fields.VELOCITY, self._read_buf)
        self._set_data = _batched_data(fields.VELOCITY, self._vel_buf)
        self._set_arr = self._vel_buf._float_arr
        self._get_fn = _ffi.addressof(_cp, "pmSpaceBodyGetIteratorFuncBatched")
        self._set_fn = _ffi.addressof(_cp, "pmSpaceBodySetIteratorFuncBatched")

    # -- contacts
    def _begin(self, arbiter: pymunk.Arbiter, space: pymunk.Space, data: object) -> None:
        a, b = arbiter.shapes
        ia, ib = self._index[a.body.id], self._index[b.body.id]  # type: ignore[union-attr]
        r, h = (ia, ib) if ia < self.n else (ib, ia)
        self.contacts.append((r, h - self.n))
        arbiter.process_collision = False

    def pop_contacts(self) -> list[tuple[int, int]]:
        out, self.contacts = self.contacts, []
        return out

    # -- state
    def place(self, robot_pos: np.ndarray, human_pos: np.ndarray) -> None:
        for k, p in enumerate(np.concatenate([robot_pos, human_pos]).reshape(-1, 2)):
            self.bodies[k].position = (float(p[0]), float(p[1]))
            self.bodies[k].velocity = (0.0, 0.0)
        self.read()

    def set_velocities(self, robot_vel: np.ndarray, human_vel: np.ndarray) -> None:
        """Command every body's velocity (after ``guard_velocities``) in one batched call.

        One kernel writes the guarded velocities into the record array that a persistent
        ``pymunk.batch.Buffer`` exports to Chipmunk (set up once in ``__init__``), so a call
        copies nothing on the Python side."""
        _pack_velocities(np.ascontiguousarray(robot_vel, dtype=np.float64),
                         np.ascontiguousarray(human_vel, dtype=np.float64), self.pos,
                         self._radius, self.layout.boxes, self.guard_horizon, self._ours,
                         self._slot, self._records)
        self._push_velocities()

    def set_velocities_polar(self, speed: np.ndarray, cos: np.ndarray, sin: np.ndarray,
                             human_vel: np.ndarray) -> None:
        """:meth:`set_velocities` with the robots' velocities ``speed * (cos, sin)`` [n]
        (float64; the products taken in the kernel, the same IEEE products as numpy's)."""
        _pack_polar(speed, cos, sin, np.ascontiguousarray(human_vel, dtype=np.float64),
                    self.pos, self._radius, self.layout.boxes, self.guard_horizon, self._ours,
                    self._slot, self._records)
        self._push_velocities()

    def _push_velocities(self) -> None:
        """Hand the packed records to Chipmunk (``pymunk.batch.set_space_bodies``)."""
        # pymunk.batch.set_space_bodies: the iteration starts at record 0
        arr = self._set_arr
        num = arr.num
        arr.num = 0
        _cp.cpSpaceEachBody(self.space._space, self._set_fn, self._set_data)
        arr.num = num

    def read(self) -> None:
        """Refresh ``pos`` and ``vel`` [n+m, 2] from pymunk."""
        self._read_arr.num = 0  # pymunk.batch.get_space_bodies after Buffer.clear()
        _cp.cpSpaceEachBody(self.space._space, self._get_fn, self._get_data)
        if self._read_arr.num != self._n_floats:
            raise RuntimeError(f"pymunk.batch read {self._read_arr.num} values, expected "
                               f"{self._n_floats} (4 per body record)")
        _unpack_records(self._read_rows, self._ours, self._slot, self.pos, self.vel)

    def step(self, substeps: int) -> None:
        """``substeps`` physics steps of ``dt``, then :meth:`read`.

        ``pymunk.Space.step`` wraps Chipmunk's ``cpSpaceStep`` in Python bookkeeping for bodies
        added, removed or scheduled from inside callbacks (~2 us per call, 20 calls per cycle
        at the default rates). This world adds its bodies once, before the first step, and its
        callbacks only flag contacts, so after that first step the loop calls ``cpSpaceStep``
        itself, with the space locked as ``Space.step`` locks it: the same C calls in the same
        order, so the same physics bit for bit (pymunk is pinned; ``tests/sim/test_world.py``
        checks the two paths agree). Anything the wrapper would have to handle raises."""
        space = self.space
        if space._bodies_to_check or space._add_later or space._remove_later \
                or space._post_step_callbacks or space._removed_shapes or space.threaded:
            space.step(self.dt)  # the first step checks the new bodies
            substeps -= 1
        handle, dt, cp_step = space._space, self.dt, _cp.cpSpaceStep
        space._locked = True
        try:
            for _ in range(substeps):
                cp_step(handle, dt)
        finally:
            space._locked = False
        if space._add_later or space._remove_later or space._post_step_callbacks \
                or space._removed_shapes:
            raise RuntimeError("a pymunk callback scheduled a change of the space; World.step "
                               "steps Chipmunk directly and does not handle that")
        self.read()

    # views of ``pos``/``vel`` (updated in place by every read), made once: a slice per access
    # cost more than the property
    @property
    def robot_pos(self) -> np.ndarray:
        return self._views[0]

    @property
    def human_pos(self) -> np.ndarray:
        return self._views[1]

    @property
    def robot_vel(self) -> np.ndarray:
        return self._views[2]

    @property
    def human_vel(self) -> np.ndarray:
        return self._views[3]
