"""A PyTorch policy (Debian's python3-torch): a tiny MLP from (target points, speed) to control.

Without weights it fits itself, seeded and on one thread, to the rule policy's controls on random
inputs (a few seconds), and can save them; with weights=FILE.pt it loads a state dict.
    PYTHONPATH=python python3 -m criticvla_client serve examples/remote/torch_policy.py:TorchPolicy \
        --arg weights=/tmp/tiny.pt --port 8000
    PYTHONPATH=python python3 examples/remote/torch_policy.py --save /tmp/tiny.pt   # fit and save only
"""
import os
import sys

import numpy as np
import torch

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from rule_policy import RulePolicy  # noqa: E402

torch.set_num_threads(1)


class TinyNet(torch.nn.Module):
    def __init__(self):
        super().__init__()
        self.body = torch.nn.Sequential(torch.nn.Linear(9, 64), torch.nn.Tanh(), torch.nn.Linear(64, 3))

    def forward(self, x):
        y = self.body(x)
        return torch.cat([torch.tanh(y[:, :1]), torch.sigmoid(y[:, 1:])], dim=1)  # steer, throttle, brake


def features(tp, speed):
    tp = np.asarray(tp, dtype=np.float32).reshape(-1, 2)[:4]
    tp = np.vstack([tp, np.repeat(tp[-1:], 4 - len(tp), axis=0)]) if len(tp) < 4 else tp
    return np.concatenate([tp.reshape(-1) / 50.0, [speed / 10.0]]).astype(np.float32)


def fit(steps=600, seed=0):
    rng = np.random.default_rng(seed)
    torch.manual_seed(seed)
    teacher = RulePolicy()
    xs, ys = [], []
    for _ in range(4000):
        ahead = np.array([5.0, 15.0, 30.0, 50.0])
        curv = rng.uniform(-0.02, 0.02)
        tp = np.stack([ahead, curv * ahead ** 2 + rng.uniform(-1.5, 1.5)], axis=1)
        v = rng.uniform(0, 10)
        a = teacher.infer({"target_points": tp, "speed": v})
        xs.append(features(tp, v))
        ys.append([a["steer"], a["throttle"], a["brake"]])
    x, y = torch.tensor(np.array(xs)), torch.tensor(np.array(ys, dtype=np.float32))
    net = TinyNet()
    opt = torch.optim.Adam(net.parameters(), lr=3e-3)
    for _ in range(steps):
        opt.zero_grad()
        loss = torch.nn.functional.mse_loss(net(x), y)
        loss.backward()
        opt.step()
    return net


class TorchPolicy:
    def __init__(self, weights=""):
        self.net = TinyNet()
        if weights and os.path.exists(weights):
            self.net.load_state_dict(torch.load(weights))
        else:
            self.net = fit()
            if weights:
                torch.save(self.net.state_dict(), weights)
        self.net.eval()
        self.metadata = {"name": "torch_tiny_mlp", "version": "1", "action": "control", "cameras": [], "hz": 10}

    @torch.no_grad()
    def infer(self, obs):
        x = torch.from_numpy(features(obs["target_points"], float(obs["speed"])))[None]
        steer, throttle, brake = (float(v) for v in self.net(x)[0])
        return {"steer": steer, "throttle": throttle, "brake": 1.0 if brake > 0.5 else 0.0}


if __name__ == "__main__":
    if len(sys.argv) == 3 and sys.argv[1] == "--save":
        torch.save(fit().state_dict(), sys.argv[2])
        print(f"saved {sys.argv[2]}")
    else:
        sys.exit(__doc__)
