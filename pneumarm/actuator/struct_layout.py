"""Byte offsets of mjModel / mjData fields, for native callbacks that read them.

Native (numba) callbacks receive raw ``mjModel*`` / ``mjData*`` pointers. They read the fields
they need at byte offsets computed here from the struct declarations that MuJoCo ships in
``mujoco.introspect``, rebuilt as ``ctypes`` structures so the C alignment rules apply. The
offsets are verified against live arrays of a compiled model at import, so a MuJoCo release
with a different layout fails loudly instead of corrupting memory.
"""

from __future__ import annotations

import ctypes
from functools import cache
from typing import Any

import mujoco
from llvmlite import ir
from mujoco.introspect import ast_nodes, structs
from numba import types
from numba.extending import intrinsic

_SCALARS: dict[str, Any] = {
    "mjtNum": ctypes.c_double,
    "double": ctypes.c_double,
    "float": ctypes.c_float,
    "mjtSize": ctypes.c_int64,
    "int": ctypes.c_int,
    "mjtBool": ctypes.c_ubyte,
    "mjtByte": ctypes.c_ubyte,
    "char": ctypes.c_char,
    "unsigned char": ctypes.c_ubyte,
    "size_t": ctypes.c_size_t,
    "uintptr_t": ctypes.c_size_t,
    "uint64_t": ctypes.c_uint64,
    "int64_t": ctypes.c_int64,
}


def _ctype(decl: Any) -> Any:
    if isinstance(decl, ast_nodes.PointerType):
        return ctypes.c_void_p
    if isinstance(decl, ast_nodes.ArrayType):
        inner = _ctype(decl.inner_type)
        for extent in reversed(decl.extents):
            inner = inner * extent
        return inner
    if isinstance(decl, ast_nodes.AnonymousStructDecl):
        return _structure("anonymous", decl.fields)
    if isinstance(decl, ast_nodes.ValueType):
        if decl.name in _SCALARS:
            return _SCALARS[decl.name]
        if decl.name in structs.STRUCTS:
            return _named_structure(decl.name)
        if decl.name.startswith("mjt"):  # enums are C ints
            return ctypes.c_int
    raise TypeError(f"cannot map MuJoCo type {decl!r} to ctypes")


def _structure(name: str, fields: Any) -> Any:
    members = [(field.name, _ctype(field.type)) for field in fields]
    return type(name, (ctypes.Structure,), {"_fields_": members})


@cache
def _named_structure(name: str) -> Any:
    return _structure(name, structs.STRUCTS[name].fields)


def field_offset(struct_name: str, field_name: str) -> int:
    """Byte offset of ``field_name`` inside the MuJoCo struct ``struct_name``."""
    return int(getattr(_named_structure(struct_name), field_name).offset)


def _pointer_at(address: int, offset: int) -> int:
    return int(ctypes.c_void_p.from_address(address + offset).value or 0)


def verify(model: mujoco.MjModel, data: mujoco.MjData, model_fields: tuple[str, ...],
           data_pointer_fields: tuple[str, ...]) -> None:
    """Check the computed offsets against the live arrays of ``model`` and ``data``.

    Raises:
        RuntimeError: if any pointer read at a computed offset differs from the array's
            address, i.e. the struct layout of this MuJoCo build is not the declared one.
    """
    for name in model_fields:
        expected = getattr(model, name).ctypes.data
        found = _pointer_at(model._address, field_offset("mjModel", name))
        if found != expected:
            raise RuntimeError(f"mjModel.{name}: offset check failed for mujoco {mujoco.__version__}")
    for name in data_pointer_fields:
        expected = getattr(data, name).ctypes.data
        found = _pointer_at(data._address, field_offset("mjData", name))
        if found != expected:
            raise RuntimeError(f"mjData.{name}: offset check failed for mujoco {mujoco.__version__}")
    time = ctypes.c_double.from_address(data._address + field_offset("mjData", "time")).value
    if time != data.time:
        raise RuntimeError(f"mjData.time: offset check failed for mujoco {mujoco.__version__}")


# Raw loads for compiled code that reads mjModel/mjData fields at these offsets (the actuator
# callbacks, the compiled loop). The intrinsics are typed Any: called from compiled code with the
# address only, while their Python signatures take numba's typing context first.

def _f64_pointer_intrinsic(typingctx: Any, address: Any) -> Any:
    """Reinterpret an integer address as a float64 pointer."""
    def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
        return builder.inttoptr(args[0], ir.PointerType(ir.DoubleType()))
    return types.CPointer(types.float64)(types.intp), codegen  # type: ignore[no-untyped-call]  # numba is untyped


def _load_i64_intrinsic(typingctx: Any, address: Any) -> Any:
    """The int64 at an integer address."""
    def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
        return builder.load(builder.inttoptr(args[0], ir.PointerType(ir.IntType(64))))
    return types.int64(types.intp), codegen


def _load_i32_intrinsic(typingctx: Any, address: Any) -> Any:
    """The int32 at an integer address, widened to int64."""
    def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
        value = builder.load(builder.inttoptr(args[0], ir.PointerType(ir.IntType(32))))
        return builder.sext(value, ir.IntType(64))
    return types.int64(types.intp), codegen


f64_pointer: Any = intrinsic(_f64_pointer_intrinsic)
load_i64: Any = intrinsic(_load_i64_intrinsic)
load_i32: Any = intrinsic(_load_i32_intrinsic)
