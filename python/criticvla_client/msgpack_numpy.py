"""openpi's msgpack-numpy encoding (docs/remote_policy.md).

numpy arrays travel as maps {b"__ndarray__": True, b"data": <bytes>, b"dtype": "<f4", b"shape": [..]}
and numpy scalars as {b"__npgeneric__": True, b"data": <value>, b"dtype": "<f8"}. The packer writes
those keys as bytes (msgpack bin), exactly as openpi_client.msgpack_numpy does, so an openpi server
or client reads what we write; the unpacker accepts str or bin keys.

    packb(obj) -> bytes          unpackb(data) -> obj (ndarrays read-only, as openpi's)
"""
import functools

import msgpack
import numpy as np

__all__ = ["pack_array", "unpack_array", "packb", "unpackb", "Packer"]


def pack_array(obj):
    """msgpack `default` hook: ndarray / numpy scalar -> openpi map; anything else is refused."""
    if isinstance(obj, (np.ndarray, np.generic)) and obj.dtype.kind in ("V", "O", "c"):
        raise ValueError(f"unsupported dtype: {obj.dtype}")
    if isinstance(obj, np.ndarray):
        obj = np.ascontiguousarray(obj)
        return {
            b"__ndarray__": True,
            b"data": obj.tobytes(),
            b"dtype": obj.dtype.str,
            b"shape": list(obj.shape),
        }
    if isinstance(obj, np.generic):
        return {b"__npgeneric__": True, b"data": obj.item(), b"dtype": obj.dtype.str}
    raise TypeError(f"cannot pack {type(obj).__name__}")


def _get(obj, key):
    if key in obj:
        return obj[key]
    return obj.get(key.encode())


def _text(v):
    return v.decode() if isinstance(v, bytes) else v


def unpack_array(obj):
    """msgpack `object_hook`: openpi map (str or bin keys) -> ndarray / numpy scalar."""
    if _get(obj, "__ndarray__") is True:
        dtype = np.dtype(_text(_get(obj, "dtype")))
        return np.ndarray(buffer=_get(obj, "data"), dtype=dtype, shape=tuple(_get(obj, "shape")))
    if _get(obj, "__npgeneric__") is True:
        return np.dtype(_text(_get(obj, "dtype"))).type(_get(obj, "data"))
    return obj


Packer = functools.partial(msgpack.Packer, default=pack_array)
packb = functools.partial(msgpack.packb, default=pack_array)
unpackb = functools.partial(msgpack.unpackb, object_hook=unpack_array)
