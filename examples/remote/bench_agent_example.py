"""A Bench2Drive team_code-style agent, ported by changing its two imports:
    from leaderboard.autoagents import autonomous_agent  ->  from criticvla_client import autonomous_agent
    import carla                                         ->  from criticvla_client import carla
Serve it (one agent instance per route):
    PYTHONPATH=python python3 -m criticvla_client.bench_agent examples/remote/bench_agent_example.py:GpsFollower
It reads only CARLA-convention sensors: GPS, IMU compass, speedometer and the global plan.
"""
import math

import numpy as np

from criticvla_client import autonomous_agent
from criticvla_client import carla

EARTH_RADIUS = 6378137.0


def get_entry_point():
    return "GpsFollower"


class GpsFollower(autonomous_agent.AutonomousAgent):
    def setup(self, path_to_conf_file):
        self.track = autonomous_agent.Track.SENSORS
        self.target_speed = 6.0
        self.route = None

    def sensors(self):
        return [
            {"type": "sensor.camera.rgb", "x": 1.3, "y": 0.0, "z": 2.3, "roll": 0.0, "pitch": 0.0, "yaw": 0.0,
             "width": 128, "height": 64, "fov": 100, "id": "rgb_front"},
            {"type": "sensor.other.gnss", "x": 0.0, "y": 0.0, "z": 0.0, "id": "gps"},
            {"type": "sensor.other.imu", "x": 0.0, "y": 0.0, "z": 0.0, "roll": 0.0, "pitch": 0.0, "yaw": 0.0,
             "sensor_tick": 0.05, "id": "imu"},
            {"type": "sensor.speedometer", "reading_frequency": 20, "id": "speed"},
        ]

    @staticmethod
    def gps_to_location(lat, lon):
        # CARLA's mercator inverse, geo-reference (0, 0): world x east, y south (CARLA's frame).
        x = lon * math.pi * EARTH_RADIUS / 180.0
        y = -EARTH_RADIUS * math.log(math.tan((90.0 + lat) * math.pi / 360.0))
        return np.array([x, y])

    def run_step(self, input_data, timestamp):
        if self.route is None:
            self.route = [np.array([t.location.x, t.location.y]) for t, _ in self._global_plan_world_coord]
        lat, lon, _ = input_data["gps"][1]
        pos = self.gps_to_location(lat, lon)
        yaw = input_data["imu"][1][-1] - math.pi / 2  # CARLA yaw, clockwise from +x
        speed = input_data["speed"][1]["speed"]
        while len(self.route) > 1 and np.linalg.norm(self.route[0] - pos) < 8.0:
            self.route.pop(0)
        d = self.route[0] - pos
        forward = np.array([math.cos(yaw), math.sin(yaw)])
        right = np.array([-math.sin(yaw), math.cos(yaw)])
        angle = math.atan2(d @ right, d @ forward)  # positive: the target is to the right
        control = carla.VehicleControl()
        control.steer = float(np.clip(1.5 * angle, -1.0, 1.0))  # CARLA: positive steers right
        err = self.target_speed - speed
        control.throttle = float(np.clip(0.5 * err, 0.0, 0.75))
        control.brake = 1.0 if err < -1.0 else 0.0
        return control

    def destroy(self):
        self.route = None
