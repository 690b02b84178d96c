"""python3 -m criticvla_client.bench_agent FILE.py:AgentClass [--config PATH] [--host H] [--port P]

Serves a Bench2Drive-style agent (criticvla_client.autonomous_agent.AutonomousAgent), a new agent
instance per connection (per route). The shim itself is BenchAgentPolicy in autonomous_agent.
"""
import argparse
import logging
import sys

from .__main__ import load
from .autonomous_agent import AutonomousAgent, BenchAgent, BenchAgentPolicy  # noqa: F401
from .server import PolicyServer


def main(argv=None):
    p = argparse.ArgumentParser(prog="python3 -m criticvla_client.bench_agent")
    p.add_argument("target")
    p.add_argument("--config", default="")
    p.add_argument("--host", default="127.0.0.1")
    p.add_argument("--port", type=int, default=8000)
    a = p.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="criticvla_client: %(message)s", stream=sys.stderr)
    cls = load(a.target)
    PolicyServer(factory=lambda: BenchAgentPolicy(cls, a.config), host=a.host, port=a.port).serve_forever()


if __name__ == "__main__":
    main()
