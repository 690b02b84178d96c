"""Test servers for the remote agent's faults: the package's PolicyServer around the example rule
policy, with one fault injected at observation `--at`; and raw servers for metadata faults.

    fault_server.py --port P --mode MODE [--at N]
MODE: ok | text (infer raises) | textonce (infer raises in the first episode only) | badkey | nan |
      hang (never answers) | kill (SIGKILL itself) | nometa (never sends metadata) |
      metalist (metadata is a msgpack array)
"""
import argparse
import asyncio
import os
import signal
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, "..", "..", "python"))
sys.path.insert(0, os.path.join(HERE, "..", "..", "examples", "remote"))

import msgpack  # noqa: E402
import websockets  # noqa: E402

from criticvla_client import PolicyServer  # noqa: E402
from rule_policy import RulePolicy  # noqa: E402


class Faulty:
    def __init__(self, mode, at, action):
        self.inner = RulePolicy(action=action)
        self.metadata = dict(self.inner.metadata, name=f"fault_{mode}")
        self.mode, self.at = mode, at
        self.episodes = 0  # connections that sent an observation (planning only reads the metadata)

    def infer(self, obs):
        a = self.inner.infer(obs)
        if obs["step"] == 0:
            self.episodes += 1
        if obs["step"] < self.at:
            return a
        if self.mode == "textonce" and self.episodes == 1:
            raise RuntimeError(f"injected fault at step {obs['step']} of the first episode")
        if self.mode == "text":
            raise RuntimeError(f"injected fault at step {obs['step']}")
        if self.mode == "badkey":
            a["gas"] = 1.0
        elif self.mode == "nan":
            a["steer"] = float("nan")
        elif self.mode == "hang":
            time.sleep(3600)
        elif self.mode == "kill":
            os.kill(os.getpid(), signal.SIGKILL)
        return a


async def raw(mode, port):
    async def episode(ws, path=None):
        if mode == "metalist":
            await ws.send(msgpack.packb([1, 2, 3]))
        await asyncio.sleep(3600)

    async with websockets.serve(episode, "127.0.0.1", port, ping_interval=None):
        print(f"raw server on {port}", flush=True)
        await asyncio.Future()


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--port", type=int, required=True)
    p.add_argument("--mode", default="ok")
    p.add_argument("--at", type=int, default=5)
    p.add_argument("--action", default="control")
    a = p.parse_args()
    if a.mode in ("nometa", "metalist"):
        asyncio.run(raw(a.mode, a.port))
    else:
        PolicyServer(Faulty(a.mode, a.at, a.action), port=a.port).serve_forever()


if __name__ == "__main__":
    main()
