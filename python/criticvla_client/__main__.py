"""python3 -m criticvla_client serve TARGET [--host H] [--port P] [--per-connection] [--arg k=v]...

TARGET is `module:name` or `path/to/file.py:name`; `name` is a policy class or a function returning
a policy (called with the --arg values as keyword strings), or a policy object. --per-connection
makes a new policy for every connection (one episode each; for stateful policies served to several
workers at once). Logs "serving on ws://H:P" once listening.
"""
import argparse
import importlib
import importlib.util
import inspect
import logging
import os
import sys

from .server import PolicyServer


def load(target):
    mod_name, _, attr = target.rpartition(":")
    if not mod_name or not attr:
        raise SystemExit(f"criticvla_client: TARGET '{target}': expected module:name or file.py:name")
    if mod_name.endswith(".py") or os.sep in mod_name:
        spec = importlib.util.spec_from_file_location(os.path.splitext(os.path.basename(mod_name))[0], mod_name)
        if spec is None:
            raise SystemExit(f"criticvla_client: cannot load {mod_name}")
        mod = importlib.util.module_from_spec(spec)
        sys.path.insert(0, os.path.dirname(os.path.abspath(mod_name)))
        spec.loader.exec_module(mod)
    else:
        mod = importlib.import_module(mod_name)
    try:
        return getattr(mod, attr)
    except AttributeError:
        raise SystemExit(f"criticvla_client: {mod_name} has no '{attr}'")


def main(argv=None):
    p = argparse.ArgumentParser(prog="python3 -m criticvla_client")
    sub = p.add_subparsers(dest="cmd", required=True)
    s = sub.add_parser("serve", help="serve a policy")
    s.add_argument("target")
    s.add_argument("--host", default="127.0.0.1")
    s.add_argument("--port", type=int, default=8000)
    s.add_argument("--per-connection", action="store_true")
    s.add_argument("--arg", action="append", default=[], metavar="KEY=VALUE")
    a = p.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="criticvla_client: %(message)s", stream=sys.stderr)
    kwargs = {}
    for kv in a.arg:
        k, eq, v = kv.partition("=")
        if not eq:
            raise SystemExit(f"criticvla_client: --arg '{kv}': expected KEY=VALUE")
        kwargs[k] = v
    obj = load(a.target)
    is_factory = inspect.isclass(obj) or inspect.isfunction(obj)
    if not is_factory and kwargs:
        raise SystemExit(f"criticvla_client: {a.target} is an object; --arg needs a class or a function")
    make = (lambda: obj(**kwargs)) if is_factory else (lambda: obj)
    if a.per_connection:
        server = PolicyServer(factory=make, host=a.host, port=a.port)
    else:
        server = PolicyServer(make(), host=a.host, port=a.port)
    try:
        server.serve_forever()
    except KeyboardInterrupt:
        pass


if __name__ == "__main__":
    main()
