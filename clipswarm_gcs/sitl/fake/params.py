"""The fake vehicle's parameters, held and put on the wire as PX4 does.

PX4 sends REAL32 values as floats and INT32 values bytewise in the float
field of PARAM_VALUE/PARAM_SET (MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE);
MAVSDK decodes PX4's parameters that way. REAL32 values are kept rounded to
float32 so that what is read back equals what was written.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Mapping

from pymavlink.dialects.v20 import common as mavlink

from clipswarm_gcs.px4 import PARAMS

REAL32 = mavlink.MAV_PARAM_TYPE_REAL32
INT32 = mavlink.MAV_PARAM_TYPE_INT32


def _float32(value: float) -> float:
    return struct.unpack("<f", struct.pack("<f", value))[0]


class ParamError(ValueError):
    """A parameter write PX4 would refuse (unknown name, wrong type)."""


class ParamStore:
    """Values of the parameters in `px4.PARAMS`; `version` changes on every write."""

    def __init__(self, overrides: Mapping[str, float] | None = None) -> None:
        self._values = {name: float(p.default) for name, p in PARAMS.items()}
        self.names = list(PARAMS)  # PX4 indexes parameters in name order
        self.version = 0
        for name, value in (overrides or {}).items():
            self.set(name, value)

    def __getitem__(self, name: str) -> float:
        return self._values[name]

    def int(self, name: str) -> int:
        return int(self._values[name])

    def set(self, name: str, value: float) -> None:
        spec = PARAMS.get(name)
        if spec is None:
            raise ParamError(f"unknown param: {name}")
        if not math.isfinite(value):
            raise ParamError(f"{name}: value must be finite, not {value}")
        if spec.is_int:
            if value != int(value):
                raise ParamError(f"{name} is an integer, not {value}")
            self._values[name] = float(int(value))
        else:
            self._values[name] = _float32(value)
        self.version += 1

    def wire(self, name: str) -> tuple[float, int]:
        """(param_value, param_type) of PARAM_VALUE for this parameter."""
        if PARAMS[name].is_int:
            return struct.unpack("<f", struct.pack("<i", int(self._values[name])))[0], INT32
        return self._values[name], REAL32

    def set_from_wire(self, name: str, wire_value: float, wire_type: int) -> None:
        """Apply a PARAM_SET, decoding INT32 bytewise; raises ParamError where PX4 refuses."""
        spec = PARAMS.get(name)
        if spec is None:
            raise ParamError(f"unknown param: {name}")
        if wire_type != (INT32 if spec.is_int else REAL32):
            raise ParamError(f"{name}: param type mismatch")
        if spec.is_int:
            self.set(name, struct.unpack("<i", struct.pack("<f", wire_value))[0])
        else:
            self.set(name, wire_value)


def param_assignments(texts: list[str]) -> dict[str, float]:
    """Parameters from ``NAME=VALUE`` strings, checked against `px4.PARAMS`."""
    out: dict[str, float] = {}
    for text in texts:
        name, sep, value = text.partition("=")
        name = name.strip().upper()
        if not sep or name not in PARAMS:
            raise ParamError(f"--param {text!r}: want NAME=VALUE with NAME one of {', '.join(PARAMS)}")
        try:
            out[name] = float(value)
        except ValueError:
            raise ParamError(f"--param {text!r}: {value!r} is not a number") from None
    ParamStore(out)  # same checks as at boot
    return out
