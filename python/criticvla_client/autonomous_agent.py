"""BenchAgent: Bench2Drive's AutonomousAgent shape, served through criticvla's `remote` agent.

Porting a Bench2Drive `team_code` agent: replace
    from leaderboard.autoagents import autonomous_agent      and      import carla
with
    from criticvla_client import autonomous_agent            and      from criticvla_client import carla
and serve it:
    python3 -m criticvla_client.bench_agent path/to/my_agent.py:MyAgent [--config FILE] [--port 8000]
(or BenchAgentPolicy(MyAgent, config) with PolicyServer(factory=...)).

What the agent sees, in CARLA's conventions (CARLA's y axis points right, ours left):
  - setup(path_to_conf_file), then sensors(): the first `sensor.camera.rgb` gives the image size
    the server asks for (metadata.image = [height, width]); no camera: no image is sent.
  - set_global_plan(global_plan_gps, global_plan_world_coord), before the first run_step: the route
    (observation `global_plan`) every `plan_spacing` metres plus its last point, as
    ([{'lat', 'lon', 'z'}, RoadOption.LANEFOLLOW], ...) and (carla.Transform, RoadOption) pairs.
  - run_step(input_data, timestamp): input_data[id] = (step, data) per sensor id: camera BGRA
    uint8 H x W x 4; `sensor.other.gnss` [lat, lon, alt] (CARLA's mercator with reference 0, 0);
    `sensor.other.imu` [ax, ay, az, gx, gy, gz, compass] (accelerations and rates 0; compass rad,
    0 = north, clockwise); `sensor.speedometer` {'speed': m/s}. Returns a control with steer,
    throttle, brake (carla.VehicleControl or anything with those attributes), steer positive to
    the right as in CARLA (the shim negates it for the wire, whose steer is positive to the left).
  - destroy() when the episode's connection ends.
"""
import enum
import math

import numpy as np

from . import carla

EARTH_RADIUS_EQUA = 6378137.0


class Track(enum.Enum):
    SENSORS = "SENSORS"
    MAP = "MAP"


class AutonomousAgent:
    """Base class with the leaderboard's method names; subclass it as a team_code agent does."""

    def __init__(self, carla_host=None, carla_port=None, debug=False):
        self.track = Track.SENSORS
        self._global_plan = None
        self._global_plan_world_coord = None
        self.wallclock_t0 = None

    def setup(self, path_to_conf_file):
        pass

    def sensors(self):
        return []

    def run_step(self, input_data, timestamp):
        return carla.VehicleControl()

    def destroy(self):
        pass

    def set_global_plan(self, global_plan_gps, global_plan_world_coord):
        self._global_plan = global_plan_gps
        self._global_plan_world_coord = global_plan_world_coord


BenchAgent = AutonomousAgent


def xy_to_gps(x, y):
    """Our world (x east, y north) -> CARLA's [lat, lon] for geo-reference (0, 0)."""
    lon = x * 180.0 / (math.pi * EARTH_RADIUS_EQUA)
    lat = 360.0 * math.atan(math.exp(y / EARTH_RADIUS_EQUA)) / math.pi - 90.0
    return lat, lon


def compass_of(yaw):
    """Our yaw (counter-clockwise from east) -> CARLA's compass (clockwise from north), [0, 2 pi)."""
    return (math.pi / 2 - yaw) % (2 * math.pi)


class BenchAgentPolicy:
    """Adapts one AutonomousAgent instance (one episode) to the infer(obs) -> action interface."""

    def __init__(self, agent_class, config="", name=None, version="", plan_spacing=50.0, hz=20):
        self._cls, self._config, self._spacing = agent_class, config, float(plan_spacing)
        self._agent = agent_class()
        self._agent.setup(config)
        self._sensors = list(self._agent.sensors())
        cams = [s for s in self._sensors if s.get("type") == "sensor.camera.rgb"]
        self._camera = cams[0] if cams else None
        self.metadata = {"name": name or agent_class.__name__, "version": str(version), "action": "control",
                         "cameras": ["front"] if cams else [], "hz": int(hz)}
        if cams:
            self.metadata["image"] = [int(cams[0].get("height", 64)), int(cams[0].get("width", 128))]
        self._planned = False

    def reset(self):
        self._planned = False

    def close(self):
        self._agent.destroy()

    def _plan(self, pts):
        keep = [0]
        for i in range(1, len(pts)):
            if np.hypot(*(pts[i] - pts[keep[-1]])) >= self._spacing:
                keep.append(i)
        if keep[-1] != len(pts) - 1:
            keep.append(len(pts) - 1)
        gps, world = [], []
        for i in keep:
            x, y = float(pts[i][0]), float(pts[i][1])
            lat, lon = xy_to_gps(x, y)
            gps.append(({"lat": lat, "lon": lon, "z": 0.0}, carla.RoadOption.LANEFOLLOW))
            world.append((carla.Transform(carla.Location(x, -y, 0.0)), carla.RoadOption.LANEFOLLOW))
        self._agent.set_global_plan(gps, world)

    def infer(self, obs):
        if not self._planned:
            pts = np.asarray(obs.get("global_plan", np.zeros((0, 2))), dtype=np.float64).reshape(-1, 2)
            self._plan(pts)
            self._planned = True
        step = int(obs["step"])
        gx, gy = (float(v) for v in obs["gnss"])
        compass = compass_of(float(obs["compass"]))
        data = {}
        for s in self._sensors:
            t, sid = s.get("type"), s.get("id")
            if t == "sensor.camera.rgb" and s is self._camera:
                rgb = obs["image"]
                alpha = np.full(rgb.shape[:2] + (1,), 255, np.uint8)
                data[sid] = (step, np.concatenate([rgb[..., ::-1], alpha], axis=2))
            elif t == "sensor.other.gnss":
                lat, lon = xy_to_gps(gx, gy)
                data[sid] = (step, np.array([lat, lon, 0.0]))
            elif t == "sensor.other.imu":
                data[sid] = (step, np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, compass]))
            elif t == "sensor.speedometer":
                data[sid] = (step, {"speed": float(obs["speed"])})
        c = self._agent.run_step(data, float(obs["time"]))
        # CARLA's steer is positive to the right; the wire's (and criticvla's) to the left.
        return {"steer": float(-np.clip(c.steer, -1, 1)), "throttle": float(np.clip(c.throttle, 0, 1)),
                "brake": float(np.clip(c.brake, 0, 1))}
