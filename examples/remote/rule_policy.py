"""A rule-based policy in numpy: pure pursuit on the target points, a proportional speed law.

Stateless, so one object serves any number of connections at once. Serve it:
    PYTHONPATH=python python3 -m criticvla_client serve examples/remote/rule_policy.py:RulePolicy --port 8000
Options (--arg KEY=VALUE): action=control|plan, speed=<m/s> (default 6), image=HxW|none (default none:
the policy reads no camera; HxW asks for the front camera at that size and reports its mean).
"""
import numpy as np

WHEELBASE, MAX_STEER = 2.9, 0.61  # m; rad of road-wheel angle at steer = 1 (criticvla's car)


class RulePolicy:
    def __init__(self, action="control", speed="6", image="none"):
        if action not in ("control", "plan"):
            raise ValueError(f"action={action}: expected control or plan")
        self.action, self.speed = action, float(speed)
        self.metadata = {"name": "rule_policy", "version": "1", "action": action, "hz": 10}
        if image == "none":
            self.metadata["cameras"] = []
        else:
            h, w = (int(v) for v in image.split("x"))
            self.metadata.update(cameras=["front"], image=[h, w])

    def aim(self, tp, lookahead):
        """The first target point at least `lookahead` m away (the last one otherwise), ego frame."""
        d = np.hypot(tp[:, 0], tp[:, 1])
        i = int(np.argmax(d >= lookahead)) if (d >= lookahead).any() else len(tp) - 1
        return tp[i]

    def infer(self, obs):
        tp = np.asarray(obs["target_points"], dtype=np.float64)
        v = float(obs["speed"])
        out = {}
        if "image" in obs:
            out["critique"] = f"mean pixel {float(obs['image'].mean()):.1f}"
        if self.action == "plan":
            # Route: 1..20 m along the polyline ego -> target points; speed: where we are at 0.25..2.5 s.
            # Near the route's end the target points coincide: continue past the last one.
            pts = np.vstack([[0.0, 0.0], tp])
            d = pts[-1] - pts[0]
            pts = np.vstack([pts, pts[-1] + 50.0 * d / max(np.hypot(*d), 1e-6)])
            seg = np.hypot(*np.diff(pts, axis=0).T)
            cum = np.concatenate([[0.0], np.cumsum(seg)])
            def along(s):
                s = np.minimum(s, cum[-1])
                return np.stack([np.interp(s, cum, pts[:, 0]), np.interp(s, cum, pts[:, 1])], axis=1)
            out["route"] = along(np.arange(1, 21, dtype=np.float64)).astype(np.float32)
            out["speed"] = along(self.speed * 0.25 * np.arange(1, 11)).astype(np.float32)
            out["plan"] = f"follow the route at {self.speed:g} m/s"
            return out
        x, y = self.aim(tp, np.clip(3.0 + 0.6 * v, 4.0, 15.0))
        alpha = np.arctan2(y, x)
        delta = np.arctan(2.0 * WHEELBASE * np.sin(alpha) / max(np.hypot(x, y), 1.0))
        err = self.speed - v
        out.update(steer=float(np.clip(delta / MAX_STEER, -1, 1)), throttle=float(np.clip(0.5 * err, 0, 0.75)),
                   brake=float(1.0 if err < -1.0 else 0.0))
        return out
