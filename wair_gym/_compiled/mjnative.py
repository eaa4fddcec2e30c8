"""MuJoCo's C step and MjData's variable-size fields, for compiled code.

An environment step is compiled except for the physics. Calling ``mj_step`` through the Python
bindings in between, then fetching the contact list and the constraint forces as NumPy views
(their length changes every step) costs about as much per step as all the reward terms together.
Compiled code can do both itself if it knows:

* the address of the C function ``mj_step`` in the MuJoCo library the bindings loaded, and
* where MjData keeps ``ncon``, ``nefc``, the pointers ``contact`` and ``efc_force`` and the
  warning counters, and how ``mjContact`` is laid out. These byte offsets change between MuJoCo
  versions; they are computed from the struct declarations that the mujoco package ships
  (``mujoco.introspect``), then checked against the bindings' own values in probe states with
  different numbers of contacts.

:func:`step_layout` does this once per process. If anything is missing or does not check out it
returns None, and the environment steps through the bindings instead (the same results, tested).
Setting the environment variable ``WAIR_GYM_NATIVE_STEP=0`` forces that path.

One behaviour differs: an internal MuJoCo error (``mju_error``, e.g. its memory arena
exhausted) inside a native step ends the process instead of raising ``mujoco.FatalError``.
Instabilities are warnings, not errors, and are reported as before (``physics_error``).
"""

from __future__ import annotations

import ctypes
import functools
import glob
import os
from typing import NamedTuple

import mujoco
import numpy as np
from llvmlite import ir
from numba import carray, types
from numba.core import cgutils
from numba.extending import intrinsic

from wair_gym._compiled.jit import kernel
from wair_gym._compiled.views import _address_as_pointer

ENV_SWITCH = "WAIR_GYM_NATIVE_STEP"

# Layout vector (int64) handed to the kernels; the first three entries are per (model, data).
(L_MJ_STEP, L_MODEL, L_DATA, L_NCON, L_NEFC, L_CONTACT, L_EFC_FORCE, L_WARNING_NUMBER,
 L_WARNING_STRIDE, L_CONTACT_SIZE, L_C_DIM, L_C_GEOM1, L_C_GEOM2, L_C_EFC_ADDRESS, L_C_FRAME,
 L_C_POS, L_C_GEOM) = range(17)
LAYOUT_SIZE = 17


class StepLayout(NamedTuple):
    """Byte offsets in MjData (``ncon`` .. ``warning_number``) and in mjContact (``contact_*``),
    and the address of ``mj_step``."""

    mj_step: int
    ncon: int
    nefc: int
    contact: int
    efc_force: int
    warning_number: int
    warning_stride: int
    contact_size: int
    contact_dim: int
    contact_geom1: int
    contact_geom2: int
    contact_efc_address: int
    contact_frame: int
    contact_pos: int
    contact_geom: int

    def vector(self, model: mujoco.MjModel, data: mujoco.MjData) -> np.ndarray:
        """The int64 layout vector of the kernels for ``model`` and ``data``."""
        v = np.zeros(LAYOUT_SIZE, dtype=np.int64)
        v[L_MJ_STEP], v[L_MODEL], v[L_DATA] = self.mj_step, model._address, data._address
        v[L_NCON:] = self[1:]
        return v


_SCALARS = {
    "int": ctypes.c_int,
    "unsigned int": ctypes.c_uint,
    "mjtNum": ctypes.c_double,
    "float": ctypes.c_float,
    "mjtSize": ctypes.c_int64,
    "size_t": ctypes.c_size_t,
    "uintptr_t": ctypes.c_size_t,
    "uint64_t": ctypes.c_uint64,
    "mjtByte": ctypes.c_ubyte,
    "mjtBool": ctypes.c_bool,
    "char": ctypes.c_char,
}


def _ctype(node: object) -> type:
    """The ctypes type of a ``mujoco.introspect`` type node (KeyError if unknown)."""
    from mujoco.introspect import ast_nodes

    if isinstance(node, ast_nodes.PointerType):
        return ctypes.c_void_p
    if isinstance(node, ast_nodes.ArrayType):
        t = _ctype(node.inner_type)
        for n in reversed(node.extents):
            t = t * int(n)
        return t
    if isinstance(node, ast_nodes.ValueType):
        if node.name in _SCALARS:
            return _SCALARS[node.name]
        return _struct(node.name)
    raise KeyError(type(node).__name__)


@functools.cache
def _struct(name: str) -> type:
    from mujoco.introspect import structs

    decl = structs.STRUCTS[name]
    fields = [(f.name, _ctype(f.type)) for f in decl.fields]
    return type(name, (ctypes.Structure,), {"_fields_": fields})


def _library_path() -> str | None:
    folder = os.path.dirname(mujoco.__file__)
    for pattern in ("libmujoco.so*", "libmujoco*.dylib", "mujoco.dll"):
        found = sorted(glob.glob(os.path.join(folder, pattern)))
        if found:
            return found[0]
    return None


_PROBE_XML = """
<mujoco>
  <worldbody>
    <geom name="floor" type="plane" size="5 5 0.1"/>
    <body pos="0 0 1"><freejoint/><geom type="sphere" size="0.1"/></body>
    <body pos="1 0 1"><freejoint/><geom type="sphere" size="0.1"/></body>
    <body pos="2 0 1"><freejoint/><geom type="sphere" size="0.1"/></body>
  </worldbody>
</mujoco>
"""


def _probe_states() -> tuple[mujoco.MjModel, list[mujoco.MjData]]:
    """States with 0 to 3 contacts (spheres resting on the floor or held up)."""
    model = mujoco.MjModel.from_xml_string(_PROBE_XML)
    states = []
    for n_down in range(4):
        data = mujoco.MjData(model)
        for body in range(3):
            data.qpos[7 * body + 2] = 0.099 if body < n_down else 1.0
        mujoco.mj_forward(model, data)
        states.append(data)
    return model, states


def _discover() -> StepLayout | None:
    if os.environ.get(ENV_SWITCH, "1").strip() in ("0", "false", "no", "off"):
        return None
    path = _library_path()
    if path is None:
        return None
    try:
        mj_step = ctypes.cast(ctypes.CDLL(path).mj_step, ctypes.c_void_p).value
        layout = _struct("mjData")
        off = {name: getattr(layout, name).offset for name in
               ("ncon", "nefc", "contact", "efc_force", "warning")}
        warning_stat = _struct("mjWarningStat")
        number = off["warning"] + warning_stat.number.offset
        stride = ctypes.sizeof(warning_stat)
    except (AttributeError, KeyError, OSError, TypeError, ImportError):
        return None
    _, states = _probe_states()
    con = states[3].contact
    contact_base = con.dist.ctypes.data
    contact = {
        "size": con.dist.strides[0],
        "dim": con.dim.ctypes.data - contact_base,
        "geom1": con.geom1.ctypes.data - contact_base,
        "geom2": con.geom2.ctypes.data - contact_base,
        "efc_address": con.efc_address.ctypes.data - contact_base,
        "frame": con.frame.ctypes.data - contact_base,
        "pos": con.pos.ctypes.data - contact_base,
        "geom": con.geom.ctypes.data - contact_base,
    }
    for data in states:
        base = data._address
        if (ctypes.c_int.from_address(base + off["ncon"]).value != data.ncon
                or ctypes.c_int.from_address(base + off["nefc"]).value != data.nefc):
            return None
        if data.ncon and ctypes.c_void_p.from_address(base + off["contact"]).value != (
                data.contact.dist.ctypes.data):
            return None
        if data.nefc and ctypes.c_void_p.from_address(base + off["efc_force"]).value != (
                data.efc_force.ctypes.data):
            return None
        if base + number != data.warning.number.ctypes.data or (
                data.warning.number.strides[0] != stride):
            return None
    if len({d.ncon for d in states}) < 4:
        return None
    return StepLayout(
        mj_step, off["ncon"], off["nefc"], off["contact"], off["efc_force"], number, stride,
        contact["size"], contact["dim"], contact["geom1"], contact["geom2"],
        contact["efc_address"], contact["frame"], contact["pos"], contact["geom"],
    )


@functools.cache
def step_layout() -> StepLayout | None:
    """The native step's layout in this process, or None where it cannot be used."""
    return _discover()


# --- compiled side ---
@intrinsic
def _call_step(typingctx, fn, model, data):
    """Call ``void fn(const mjModel*, mjData*)`` at address ``fn``."""
    if not all(isinstance(t, types.Integer) for t in (fn, model, data)):
        return None

    def codegen(context, builder, signature, args):
        fnty = ir.FunctionType(ir.VoidType(), [cgutils.voidptr_t, cgutils.voidptr_t])
        target = builder.inttoptr(args[0], fnty.as_pointer())
        builder.call(target, [builder.inttoptr(args[1], cgutils.voidptr_t),
                              builder.inttoptr(args[2], cgutils.voidptr_t)])
        return context.get_dummy_value()

    return types.void(fn, model, data), codegen


@kernel
def _i32(address: int) -> int:
    return carray(_address_as_pointer(address), (1,), np.int32)[0]


@kernel
def _i64(address: int) -> int:
    return carray(_address_as_pointer(address), (1,), np.int64)[0]


@kernel
def native_mj_step(layout: np.ndarray, nstep: int) -> None:
    """``nstep`` calls of MuJoCo's ``mj_step`` on the layout vector's model and data."""
    for _ in range(nstep):
        _call_step(layout[L_MJ_STEP], layout[L_MODEL], layout[L_DATA])


@kernel
def native_contacts(
    layout: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Copies of MjData's contact fields: (geom (ncon, 2), geom1, geom2, efc_address, dim
    (ncon,) int32, frame (ncon, 9), pos (ncon, 3))."""
    d = layout[L_DATA]
    n = _i32(d + layout[L_NCON])
    base = _i64(d + layout[L_CONTACT])
    size = layout[L_CONTACT_SIZE]
    geom = np.empty((n, 2), dtype=np.int32)
    geom1 = np.empty(n, dtype=np.int32)
    geom2 = np.empty(n, dtype=np.int32)
    efc_address = np.empty(n, dtype=np.int32)
    dim = np.empty(n, dtype=np.int32)
    frame = np.empty((n, 9))
    pos = np.empty((n, 3))
    for c in range(n):
        at = base + c * size
        g = carray(_address_as_pointer(at + layout[L_C_GEOM]), (2,), np.int32)
        geom[c, 0], geom[c, 1] = g[0], g[1]
        geom1[c] = _i32(at + layout[L_C_GEOM1])
        geom2[c] = _i32(at + layout[L_C_GEOM2])
        efc_address[c] = _i32(at + layout[L_C_EFC_ADDRESS])
        dim[c] = _i32(at + layout[L_C_DIM])
        f = carray(_address_as_pointer(at + layout[L_C_FRAME]), (9,), np.float64)
        for k in range(9):
            frame[c, k] = f[k]
        p = carray(_address_as_pointer(at + layout[L_C_POS]), (3,), np.float64)
        for k in range(3):
            pos[c, k] = p[k]
    return geom, geom1, geom2, efc_address, dim, frame, pos


@kernel
def native_contact_geoms(layout: np.ndarray) -> np.ndarray:
    """A copy of MjData's ``contact.geom`` (ncon, 2) int32."""
    d = layout[L_DATA]
    n = _i32(d + layout[L_NCON])
    base = _i64(d + layout[L_CONTACT])
    geom = np.empty((n, 2), dtype=np.int32)
    for c in range(n):
        g = carray(_address_as_pointer(base + c * layout[L_CONTACT_SIZE] + layout[L_C_GEOM]),
                   (2,), np.int32)
        geom[c, 0], geom[c, 1] = g[0], g[1]
    return geom


@kernel
def native_efc_force(layout: np.ndarray) -> np.ndarray:
    """MjData's ``efc_force`` (nefc,) (a view, not a copy)."""
    d = layout[L_DATA]
    n = _i32(d + layout[L_NEFC])
    return carray(_address_as_pointer(_i64(d + layout[L_EFC_FORCE])), (n,), np.float64)


@kernel
def native_warning_numbers(layout: np.ndarray, n: int) -> np.ndarray:
    """MjData's ``warning[:n].number`` (a copy)."""
    d = layout[L_DATA]
    out = np.empty(n, dtype=np.int32)
    for k in range(n):
        out[k] = _i32(d + layout[L_WARNING_NUMBER] + k * layout[L_WARNING_STRIDE])
    return out
