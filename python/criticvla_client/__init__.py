"""criticvla_client: evaluate your own driving model with criticvla's `remote` agent.

Pure Python on Debian's python3-websockets, python3-msgpack and python3-numpy. The wire is
openpi's WebSocket + msgpack-numpy protocol; docs/remote_policy.md is its full description.

    from criticvla_client import PolicyServer
    PolicyServer(MyPolicy(), port=8000).serve_forever()

Serve from the command line:  python3 -m criticvla_client serve module:Object [--port 8000]
"""
from . import msgpack_numpy
from .server import PolicyServer

__all__ = ["PolicyServer", "msgpack_numpy"]
__version__ = "0.1.0"
