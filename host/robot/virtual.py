"""The robot without hardware: a simulated world (tags on the floor, the lit beacon at the
nest), the stand-in firmware driving a simulated body over a pseudo-terminal, and camera
frames rendered from the body's true pose. The app runs against it unchanged: the same link,
the same detectors, the same controller.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import httpx
import numpy as np

from harvester_common.units import CELL_CM  # one resource per cell, as in the simulator
from host.nest import db, principals, records
from host.nest.inprocess import InProcessServer

from .body import RobotGeometry
from .camera import BareFloorCensus, BareFloorFrame, SyntheticSource
from .controller import FIRMWARE_PARAM_KEYS
from .nest_client import tls_context
from .noise import PrefetchedNormals
from .render import (BEACON_RADIUS_CM, BeaconScene, FrontCamera, Lighting, PlacedTag, beacon_frame,
                     floor_frame, floor_texture)
from .virtual_firmware import Body, PtyPort, VirtualFirmware

TAG_CM = 2.0
RANGER_CONE_DEG = 15.0
_BIN_CM = 32.0  # a down camera's patch is about 16 × 12 cm


@dataclass
class World:
    """Tags by id at (x, y, angle) in cm around the beacon at (0, 0)."""
    tags: dict[int, tuple[float, float, float]] = field(default_factory=dict)
    beacon_lit: bool = True
    # the tags binned in squares of _BIN_CM, for a camera's look round one place (tags_near)
    _bins: tuple | None = field(default=None, init=False, repr=False, compare=False)

    def tags_near(self, x: float, y: float, radius_cm: float) -> list[tuple[int, tuple[float, float, float]]]:
        """(tag id, (x, y, angle)) of every tag within radius_cm of (x, y) and some beyond it, in
        the order of `tags`: a camera's look tests these, not the whole floor. The bins are made
        again whenever `tags` is another dict or has another length."""
        tags = self.tags
        if self._bins is None or self._bins[0] is not tags or self._bins[1] != len(tags):
            bins: dict[tuple[int, int], list] = {}
            for order, (tag_id, where) in enumerate(tags.items()):
                bins.setdefault((math.floor(where[0] / _BIN_CM), math.floor(where[1] / _BIN_CM)), []).append(
                    (order, tag_id, where))
            self._bins = (tags, len(tags), bins)
        bins = self._bins[2]
        # one bin more each way: a tag on a bin's edge is never missed by a rounding of the division
        i0, i1 = math.floor((x - radius_cm) / _BIN_CM) - 1, math.floor((x + radius_cm) / _BIN_CM) + 1
        j0, j1 = math.floor((y - radius_cm) / _BIN_CM) - 1, math.floor((y + radius_cm) / _BIN_CM) + 1
        if (i1 - i0 + 1) * (j1 - j0 + 1) > len(bins):
            return list(tags.items())
        near = [item for i in range(i0, i1 + 1) for j in range(j0, j1 + 1) for item in bins.get((i, j), ())]
        near.sort()
        return [(tag_id, where) for _, tag_id, where in near]

    @classmethod
    def piles(cls, rng: np.random.Generator, sizes=(16, 8, 8, 4, 4, 1, 1, 1, 1), radius_cm: float = 350.0,
              clear_cm: float = 80.0) -> "World":
        """Compact round piles on the 8 cm grid, within radius_cm, none within clear_cm of the nest."""
        occupied: set[tuple[int, int]] = set()
        tags: dict[int, tuple[float, float, float]] = {}
        next_id = 0
        for size in sizes:
            for _ in range(200):
                r = math.sqrt(rng.uniform((clear_cm + 30) ** 2, radius_cm ** 2))
                a = rng.uniform(0, 2 * math.pi)
                cx, cy = round(r * math.sin(a) / CELL_CM), round(r * math.cos(a) / CELL_CM)
                cells = sorted(((i, j) for i in range(cx - 5, cx + 6) for j in range(cy - 5, cy + 6)),
                               key=lambda c: (c[0] - cx) ** 2 + (c[1] - cy) ** 2)[:size]
                if not any((i + di, j + dj) in occupied for i, j in cells for di in (-1, 0, 1) for dj in (-1, 0, 1)):
                    break
            for i, j in cells:
                if (i, j) in occupied:  # no room found for a whole pile: place what fits
                    continue
                occupied.add((i, j))
                tags[next_id] = (i * CELL_CM, j * CELL_CM, float(rng.uniform(0, 360)))
                next_id += 1
        return cls(tags)

    @classmethod
    def scattered(cls, rng: np.random.Generator, n: int, r_min_cm: float = 80.0, r_max_cm: float = 250.0) -> "World":
        """n single tags on distinct cells, uniform over the ring r_min_cm … r_max_cm."""
        cells: dict[tuple[int, int], None] = {}
        while len(cells) < n:
            r = math.sqrt(rng.uniform(r_min_cm ** 2, r_max_cm ** 2))
            a = rng.uniform(0, 2 * math.pi)
            cells.setdefault((round(r * math.sin(a) / CELL_CM), round(r * math.cos(a) / CELL_CM)))
        return cls({k: (i * CELL_CM, j * CELL_CM, float(rng.uniform(0, 360))) for k, (i, j) in enumerate(cells)})

    def ranger(self, body: Body, radius_cm: float) -> float:
        """Ultrasound from the robot's front: the beacon's surface when it is in the cone."""
        facing = body.facing
        h = math.radians(facing)
        return self._beacon_range(body.x + radius_cm * math.sin(h), body.y + radius_cm * math.cos(h), facing)

    @staticmethod
    def _beacon_range(fx: float, fy: float, facing: float) -> float:
        """The beacon's surface seen from a ranger at (fx, fy) facing `facing`, else 300."""
        d = math.hypot(fx, fy)
        bearing = math.degrees(math.atan2(-fx, -fy)) - facing
        bearing = (bearing + 180.0) % 360.0 - 180.0
        if abs(bearing) > RANGER_CONE_DEG or d - BEACON_RADIUS_CM > 300.0:
            return 300.0
        return max(2.0, d - BEACON_RADIUS_CM)


# Of the frames with no tag in the footprint, the share still rendered for the robot's decoder (seeded,
# on a stream of its own): enough to count false reads (none in n decoded: the rate is below 3/n at
# 95 %), few enough to cost little.
BARE_DECODE_FRACTION = 0.03
DOWN_LIGHTING = Lighting(blur_sigma=0.5, gain=0.95)  # the textures carry the grain


class DownView:
    """The down camera: the floor patch ahead of the robot, with the tags that lie in it.

    A frame with no tag in the footprint (visible() gives none) is bare floor: the one exposure of the
    frame's texture, the same pixels each time (the exposure draws nothing at random). It is handed on
    as a BareFloorFrame, rendered once per texture, and the robot's body skips its decoder on it, but
    for a seeded sample of BARE_DECODE_FRACTION (`sample_rng`, a stream of its own, so the sample
    changes no other draw). `decode_every_frame` hands every bare frame to the decoder instead,
    rendered afresh as before: the same trial, slower (the check that the skip changes nothing)."""

    def __init__(self, world: World, body: Body, geometry: RobotGeometry, rng: np.random.Generator,
                 width: int = 640, height: int = 480, sample_rng: np.random.Generator | None = None,
                 decode_every_frame: bool = False):
        self.world, self.body, self.g, self.rng = world, body, geometry, rng
        self.width, self.height = width, height
        self.textures = [floor_texture(rng, width, height) for _ in range(4)]
        self.half_w, self.half_h = width / 2 / geometry.down_px_per_cm, height / 2 / geometry.down_px_per_cm
        self._n = 0
        self.sample_rng = sample_rng if sample_rng is not None else np.random.default_rng(
            np.random.SeedSequence(0, spawn_key=(3,)))
        self.decode_every_frame = decode_every_frame
        self.census = BareFloorCensus()
        self._bare: dict[int, np.ndarray] = {}  # texture index → its exposure, read-only

    def visible(self):
        """(tag id, its angle, cm right of and ahead of the patch's centre, whole) for every tag any
        part of which lies in the camera's patch now; whole: the tag lies wholly in it."""
        b, g = self.body, self.g
        h = math.radians(b.facing)
        sin_h, cos_h = math.sin(h), math.cos(h)
        cx = b.x + g.down_offset_cm * sin_h
        cy = b.y + g.down_offset_cm * cos_h
        half_w, half_h = self.half_w, self.half_h
        near = half_w + half_h + TAG_CM
        reach = near ** 2
        paper = TAG_CM * 0.6  # half the printed square with its quiet zone
        for tag_id, (tx, ty, angle) in self.world.tags_near(cx, cy, near):
            dx, dy = tx - cx, ty - cy
            if dx * dx + dy * dy > reach:
                continue
            forward = dx * sin_h + dy * cos_h
            right = dx * cos_h - dy * sin_h
            if abs(right) < half_w + paper and abs(forward) < half_h + paper:
                yield tag_id, angle, right, forward, abs(right) < half_w - 1.5 and abs(forward) < half_h - 1.5

    def in_patch(self):
        """(tag id, its angle, cm right of and ahead of the patch's centre) for every tag that lies
        wholly in the camera's patch now."""
        for tag_id, angle, right, forward, whole in self.visible():
            if whole:
                yield tag_id, angle, right, forward

    def legible(self, tag_id: int, right: float, forward: float, whole: bool) -> bool:
        """Whether this look could read the tag (a camera with read errors overrides it)."""
        return True

    def render(self, visible: list | None = None) -> np.ndarray:
        """The frame; `visible` is this frame's visible() when the caller has it already."""
        b, g = self.body, self.g
        visible = list(self.visible()) if visible is None else visible
        self._n += 1
        index = self._n % len(self.textures)
        self.census.frames += 1
        if not visible:
            self.census.bare += 1
            if not self.decode_every_frame:
                return self._bare_frame(index, decode=bool(self.sample_rng.uniform() < BARE_DECODE_FRACTION))
        placed = [PlacedTag(tag_id, (self.width / 2 + right * g.down_px_per_cm, self.height / 2 - forward * g.down_px_per_cm),
                            TAG_CM * g.down_px_per_cm, angle - b.facing,
                            legible=self.legible(tag_id, right, forward, whole))
                  for tag_id, angle, right, forward, whole in visible]
        # over the bare floor's kept exposure (decode_every_frame: exposed whole, as before)
        frame = floor_frame(placed, self.rng, self.width, self.height, DOWN_LIGHTING, texture=self.textures[index],
                            exposed=None if self.decode_every_frame else self._exposure(index))
        if not visible:  # decode_every_frame: rendered as before, decoded and counted
            frame = frame.view(BareFloorFrame)
            frame.decode, frame.census = True, self.census
        return frame

    def _exposure(self, index: int) -> np.ndarray:
        """The texture's frame with no tag, made once: a bare frame, and what a frame with a tag is
        exposed over. DOWN_LIGHTING draws no noise, so making it draws nothing from the stream."""
        if index not in self._bare:
            exposed = floor_frame([], self.rng, self.width, self.height, DOWN_LIGHTING, texture=self.textures[index])
            exposed.flags.writeable = False  # shared by every bare frame of this texture
            self._bare[index] = exposed
        return self._bare[index]

    def _bare_frame(self, index: int, decode: bool) -> "BareFloorFrame":
        frame = self._exposure(index).view(BareFloorFrame)
        frame.decode, frame.census = decode, self.census
        return frame


class FrontView:
    """The front camera, at the robot's front, looking along its heading."""

    def __init__(self, world: World, body: Body, geometry: RobotGeometry, rng: np.random.Generator,
                 camera: FrontCamera = FrontCamera()):
        self.world, self.body, self.g, self.rng, self.camera = world, body, geometry, rng, camera
        # the frames' pixel noise, the stream's only draws from here on, drawn a frame ahead
        self.noise = PrefetchedNormals(rng, (camera.height, camera.width))

    def render(self) -> np.ndarray:
        b = self.body
        h = math.radians(b.facing)
        fx, fy = b.x + self.g.robot_radius_cm * math.sin(h), b.y + self.g.robot_radius_cm * math.cos(h)
        distance = max(BEACON_RADIUS_CM + 1.0, self.apparent_distance(math.hypot(fx, fy)))
        bearing = (math.degrees(math.atan2(-fx, -fy)) - b.facing + 180.0) % 360.0 - 180.0
        scene = BeaconScene(distance, bearing, beacon_level=252.0 if self.world.beacon_lit else 120.0,
                            reflectivity=0.8)
        return beacon_frame(scene, self.noise, self.camera)

    def apparent_distance(self, distance_cm: float) -> float:
        """The distance the beacon looks at in this frame (a camera with size noise overrides it)."""
        return distance_cm


class VirtualRobot:
    """The stand-in firmware on a pty, a body in a world, and its two cameras."""

    def __init__(self, world: World, rng: np.random.Generator, params: dict | None = None,
                 params_hash: str = "00000000", geometry: RobotGeometry = RobotGeometry(),
                 time_scale: float = 1.0, scale_error: float = 0.03, heading_bias: float = 2.0,
                 start_heading: float = 0.0):
        self.world = world
        self.body = Body(heading=start_heading, scale_error=scale_error, heading_bias=heading_bias)
        self.body.range_fn = lambda body: world.ranger(body, geometry.robot_radius_cm)
        firmware_params = {key: params[name] for key, name in FIRMWARE_PARAM_KEYS.items()} if params else {}
        self.firmware = VirtualFirmware(self.body, firmware_params, params_hash)
        self.port = PtyPort(self.firmware, time_scale=time_scale)
        self.down = SyntheticSource(DownView(world, self.body, geometry, rng).render, "virtual down camera")
        self.front = SyntheticSource(FrontView(world, self.body, geometry, rng).render, "virtual front camera")

    @property
    def path(self) -> str:
        return str(self.port.path)

    def clock(self) -> float:
        """The simulated robot's clock, seconds."""
        return self.firmware.now_ms / 1000.0

    def start(self) -> "VirtualRobot":
        self.port.start()
        return self

    def close(self) -> None:
        self.port.close()

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.close()


class LocalNest:
    """The real nest server app on a loopback port in this process (for --virtual), with a
    robot and a viewer token and a run started."""

    def __init__(self, db_path: Path, robot: str = "virtual-1", run: str | None = None, port: int = 0,
                 rate_pheromone_decay: float = 0.01, strategy: dict | None = None):
        self.db_path = Path(db_path)
        conn = db.connect(self.db_path)
        conn.execute("BEGIN")
        existing = records.principal_names(conn)  # in the transaction that adds the new ones
        suffix = 1
        name = robot
        while name in existing:  # a reused database keeps its principals; make fresh ones
            suffix += 1
            name = f"{robot}-{suffix}"
        self.robot = name
        self.robot_token = principals.add(conn, name, "robot")
        self.operator_token = principals.add(conn, f"{name}-operator", "operator")
        self.viewer_token = principals.add(conn, f"{name}-viewer", "viewer")
        conn.execute("COMMIT")
        conn.close()
        self._http = InProcessServer(self.db_path, port)
        self.port = self._http.port
        self.url = self._http.url
        self.run_name = run or f"virtual-{time.strftime('%Y%m%d-%H%M%S')}-{name}"
        self._rate = rate_pheromone_decay
        self._strategy = strategy

    @property
    def dashboard(self) -> str:
        return f"{self.url}/dashboard#token={self.viewer_token}"

    def start(self) -> "LocalNest":
        try:
            self._http.start()
        except RuntimeError:
            raise RuntimeError("the local nest server did not start") from None
        auth = {"Authorization": f"Bearer {self.operator_token}"}
        # A session never joins an earlier run: one left running by a session that died is stopped.
        current = httpx.get(self.url + "/api/v1/runs/current", headers=auth, timeout=10, verify=tls_context())
        if current.status_code == 200:
            stale = current.json()["name"]
            httpx.post(f"{self.url}/api/v1/runs/{stale}/stop", headers=auth, timeout=10,
                       verify=tls_context()).raise_for_status()
            print(f"note: stopped run {stale!r}, left running by an earlier session")
        body = {"name": self.run_name, "notes": "harvester robot --virtual"}
        if self._strategy is not None:
            body["parameters"] = self._strategy
        else:
            body["rate_pheromone_decay"] = self._rate
        r = httpx.post(self.url + "/api/v1/runs", headers=auth, timeout=10, json=body, verify=tls_context())
        r.raise_for_status()
        self._auth = auth
        return self

    def stop(self) -> None:
        """Ends the session's run, then the server."""
        try:
            httpx.post(f"{self.url}/api/v1/runs/{self.run_name}/stop", headers=self._auth, timeout=10,
                       verify=tls_context())
        except (httpx.HTTPError, AttributeError):
            pass  # the server is down already: the run stays as it was, and the next session stops it
        self._http.stop()
