"""The trivial policy `criticvla bench remote` times: a constant control, no work per step.

    python3 -m criticvla_client serve criticvla_client.bench_policy:ConstantPolicy --arg image=64x128
"""


class ConstantPolicy:
    def __init__(self, image="64x128"):
        self.metadata = {"name": "constant", "version": "1", "action": "control", "hz": 10}
        if image == "none":
            self.metadata["cameras"] = []
        else:
            h, w = (int(v) for v in image.split("x"))
            self.metadata.update(cameras=["front"], image=[h, w])
        self.action = {"steer": 0.0, "throttle": 0.3, "brake": 0.0}

    def infer(self, obs):
        return self.action
