"""A policy server written straight from docs/remote_policy.md with websockets + msgpack only: no
code shared with python/criticvla_client. It checks the observation's layout as the page states
it and answers with plan actions whose ndarray maps use str keys (the page says both are read).

    independent_server.py PORT
"""
import asyncio
import math
import struct
import sys

import msgpack
import websockets


def field(m, k):
    return m[k] if k in m else m.get(k.encode())


def ndarray(m, what):
    if not isinstance(m, dict) or field(m, "__ndarray__") is not True:
        raise ValueError(f"{what}: not an ndarray map")
    dtype = field(m, "dtype")
    dtype = dtype.decode() if isinstance(dtype, bytes) else dtype
    return dtype, list(field(m, "shape")), field(m, "data")


def f32_array(rows):
    flat = [v for r in rows for v in r]
    return {"__ndarray__": True, "data": struct.pack(f"<{len(flat)}f", *flat), "dtype": "<f4",
            "shape": [len(rows), 2]}


async def episode(ws, path=None):
    await ws.send(msgpack.packb({"name": "independent", "version": "0.1", "action": "plan", "image": [32, 64],
                                 "cameras": ["front"], "hz": 10}))
    expect = 0
    async for msg in ws:
        if not isinstance(msg, bytes):
            raise ValueError("text observation")
        obs = msgpack.unpackb(msg, raw=False)
        dt, shape, data = ndarray(obs["image"], "image")
        assert dt == "|u1" and shape == [32, 64, 3] and len(data) == 32 * 64 * 3, (dt, shape)
        dt, shape, data = ndarray(obs["target_points"], "target_points")
        assert dt == "<f4" and shape[1] == 2, (dt, shape)
        tp = struct.unpack(f"<{shape[0] * 2}f", data)
        assert obs["step"] == expect and ("global_plan" in obs) == (expect == 0), obs["step"]
        for k in ("speed", "gnss", "compass", "time", "route", "seed"):
            assert k in obs, k
        expect += 1
        # Route: straight towards the second target point; speed: 5 m/s along it.
        ang = math.atan2(tp[3], tp[2])
        route = [[i * math.cos(ang), i * math.sin(ang)] for i in range(1, 21)]
        speed = [[5.0 * 0.25 * i * math.cos(ang), 5.0 * 0.25 * i * math.sin(ang)] for i in range(1, 11)]
        await ws.send(msgpack.packb({"route": f32_array(route), "speed": f32_array(speed),
                                     "plan": "straight at the second target point"}))


async def main(port):
    async with websockets.serve(episode, "127.0.0.1", port, compression=None, max_size=None, ping_interval=None):
        print(f"independent server on {port}", flush=True)
        await asyncio.Future()


if __name__ == "__main__":
    asyncio.run(main(int(sys.argv[1])))
