"""PolicyServer: serves a policy over openpi's WebSocket + msgpack-numpy wire (docs/remote_policy.md).

    server = PolicyServer(MyPolicy(), port=8000)   # one policy object for every connection
    server = PolicyServer(factory=MyPolicy)        # a new policy object per connection (episode)
    server.serve_forever()

A policy has `infer(obs: dict) -> dict` and optionally `reset()` (called at each new connection,
before the metadata is sent) and `metadata` (a dict, merged under the server's `metadata=`).
Several connections are served at once, one episode each; infer() runs on the event loop, so calls
are serialised (as openpi's server does), which keeps a shared policy's state safe.

An exception in infer() (or a malformed observation) is sent back as one text frame holding the
traceback, then the connection is closed with code 1011, as openpi does; the client ends the route
"Failed - Agent crashed" with the exception's line. GET /healthz answers 200 "OK".
"""
import asyncio
import http
import logging
import threading
import traceback

import websockets

from . import msgpack_numpy

__all__ = ["PolicyServer"]

log = logging.getLogger("criticvla_client")
_WS_MAJOR = int(websockets.__version__.split(".")[0])


class PolicyServer:
    def __init__(self, policy=None, *, factory=None, host="127.0.0.1", port=8000, metadata=None):
        if (policy is None) == (factory is None):
            raise ValueError("PolicyServer: give a policy or a factory, not both or neither")
        self._policy = policy
        self._factory = factory
        self._host = host
        self._port = port
        self._metadata = dict(metadata or {})
        self._bound = None
        self._loop = None
        self._stop = None
        self._ready = threading.Event()

    @property
    def port(self):
        """The bound port (useful with port=0); None before the server listens."""
        return self._bound

    # --- serving -------------------------------------------------------------------------------
    def serve_forever(self):
        asyncio.run(self.run())

    def start(self):
        """Serves on a background thread; returns once listening (then `port` is set)."""
        t = threading.Thread(target=self.serve_forever, daemon=True)
        t.start()
        self._ready.wait(30)
        return self

    def stop(self):
        if self._loop and self._stop:
            self._loop.call_soon_threadsafe(self._stop.set_result, None)

    async def run(self):
        self._loop = asyncio.get_running_loop()
        self._stop = self._loop.create_future()
        kw = dict(compression=None, max_size=None, ping_interval=None)
        if _WS_MAJOR >= 14:
            from websockets.asyncio.server import serve

            async with serve(self._handler, self._host, self._port, process_request=self._health_new, **kw) as srv:
                self._listening(srv)
                await self._stop
        else:
            async with websockets.serve(self._handler_legacy, self._host, self._port,
                                        process_request=self._health_legacy, **kw) as srv:
                self._listening(srv)
                await self._stop

    def _listening(self, srv):
        self._bound = srv.sockets[0].getsockname()[1]
        log.info("serving on ws://%s:%s", self._host, self._bound)
        self._ready.set()

    @staticmethod
    async def _health_legacy(path, headers):
        if path == "/healthz":
            return http.HTTPStatus.OK, [("Content-Type", "text/plain")], b"OK\n"
        return None

    @staticmethod
    def _health_new(connection, request):
        if request.path == "/healthz":
            return connection.respond(http.HTTPStatus.OK, "OK\n")
        return None

    async def _handler_legacy(self, ws, path=None):
        await self._handler(ws)

    async def _handler(self, ws):
        policy = self._factory() if self._factory is not None else self._policy
        if hasattr(policy, "reset"):
            policy.reset()
        meta = dict(getattr(policy, "metadata", None) or {})
        meta.update(self._metadata)
        packer = msgpack_numpy.Packer()
        await ws.send(packer.pack(meta))
        while True:
            try:
                msg = await ws.recv()
            except websockets.ConnectionClosed:
                break
            try:
                if isinstance(msg, str):
                    raise ValueError("the observation came as a text frame; send msgpack in a binary frame")
                action = policy.infer(msgpack_numpy.unpackb(msg))
                await ws.send(packer.pack(action))
            except websockets.ConnectionClosed:
                break
            except Exception:
                log.exception("policy error")
                try:
                    await ws.send(traceback.format_exc())
                    await ws.close(code=1011, reason="policy error")
                except websockets.ConnectionClosed:
                    pass
                break
        if self._factory is not None and hasattr(policy, "close"):
            policy.close()
