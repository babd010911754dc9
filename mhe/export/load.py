"""Load a built export with ctypes: the raw window solve and the sliding-window API.

``CStep.window_solve(**inputs)`` takes the inputs of ``WindowSolver.step`` (numpy, any shape
with the right number of elements, column-major as CasADi) and returns its outputs plus
``kkt``; ``CStep.filter(params)`` gives a :class:`CFilter` around ``create/step/destroy``.
"""
from __future__ import annotations

import ctypes
import re
from pathlib import Path

import numpy as np

WINDOW_IN = ("data", "dt", "cpar", "theta", "sqrt_q", "huber_k", "x_prior", "prior_sqrt_info",
             "x_lb", "x_ub", "c_lb", "c_ub", "z0", "lam_x0", "lam_g0")
WINDOW_OUT = ("z", "lam_x", "lam_g", "x_nodes", "ws", "cov", "status", "kkt")
STATUS = {0: "ok", 1: "filling", 2: "retried", 3: "predicted", -1: "bad input",
          -2: "evaluation error"}


def read_config(path) -> dict:
    """The integer ``#define MHE_*`` sizes of a ``<prefix>_config.h``."""
    out = {}
    for m in re.finditer(r"^#define MHE_(\w+) (-?\d+)\s*$", Path(path).read_text(), re.M):
        out[m.group(1)] = int(m.group(2))
    return out


def _dbl(n):
    return ctypes.c_double * n


class CFilter:
    """The C sliding-window MHE (``<prefix>_create/_step/_destroy``)."""

    def __init__(self, step: "CStep", params):
        self._step = step
        self._lib = step.lib
        self._ptr = getattr(self._lib, f"{step.prefix}_create")(ctypes.byref(params))
        if not self._ptr:
            raise ValueError("create failed: a parameter is not finite (or out of memory)")

    def step(self, data, dt):
        """One shift: ``data`` (nd, shift), ``dt`` (shift,). Returns the result struct."""
        c = self._step.cfg
        d = np.asfortranarray(np.asarray(data, float).reshape(c["ND"], c["SHIFT"], order="F"))
        t = np.ascontiguousarray(np.asarray(dt, float).ravel())
        res = self._step.Result()
        getattr(self._lib, f"{self._step.prefix}_step")(
            self._ptr, d.ctypes.data_as(ctypes.POINTER(ctypes.c_double)),
            t.ctypes.data_as(ctypes.POINTER(ctypes.c_double)), ctypes.byref(res))
        return res

    def close(self):
        if self._ptr:
            getattr(self._lib, f"{self._step.prefix}_destroy")(self._ptr)
            self._ptr = None

    def __del__(self):
        self.close()


class CStep:
    """A built export's library (``lib<prefix>.so`` in ``folder``, or ``library``)."""

    def __init__(self, folder, prefix: str = "mhe", library=None):
        folder = Path(folder)
        self.prefix = prefix
        self.cfg = read_config(folder / f"{prefix}_config.h")
        library = folder / f"lib{prefix}.so" if library is None else Path(library)
        self.lib = ctypes.CDLL(str(library.resolve()))
        c = self.cfg
        nx, nca, nta, nw = c["NX"], c["NCPAR_A"], c["NTHETA_A"], c["NW"]
        n1 = c["N"] + 1

        class Params(ctypes.Structure):
            _fields_ = [("cpar", _dbl(nca)), ("theta", _dbl(nta)), ("sqrt_q", _dbl(nw)),
                        ("huber_k", ctypes.c_double), ("x_lb", _dbl(nx)), ("x_ub", _dbl(nx)),
                        ("c_lb", _dbl(c["NC_A"])), ("c_ub", _dbl(c["NC_A"])),
                        ("x0", _dbl(nx)), ("p0", _dbl(nx * nx)), ("feas_tol", ctypes.c_double),
                        ("du_tol", ctypes.c_double), ("inflate", ctypes.c_double)]

        class Result(ctypes.Structure):
            _fields_ = [("status", ctypes.c_int), ("first_node", ctypes.c_int),
                        ("warm_failed", ctypes.c_int), ("x", _dbl(nx * n1)),
                        ("var", _dbl(nx * n1)), ("cov_last", _dbl(nx * nx)),
                        ("cost", ctypes.c_double), ("infeasibility", ctypes.c_double),
                        ("stationarity", ctypes.c_double)]

        self.Params, self.Result = Params, Result
        lib, p = self.lib, prefix
        getattr(lib, f"{p}_create").restype = ctypes.c_void_p
        getattr(lib, f"{p}_create").argtypes = [ctypes.c_void_p]
        getattr(lib, f"{p}_step").argtypes = [ctypes.c_void_p, ctypes.c_void_p,
                                               ctypes.c_void_p, ctypes.c_void_p]
        getattr(lib, f"{p}_destroy").argtypes = [ctypes.c_void_p]
        getattr(lib, f"{p}_window_solve").argtypes = [ctypes.c_void_p, ctypes.c_void_p,
                                                       ctypes.c_void_p]
        self._default = self.default_params()
        self._raw = getattr(lib, f"{p}_create")(ctypes.byref(self._default))
        self._sizes_in = self._sizes(f"{p}_window_sparsity_in", len(WINDOW_IN))
        self._sizes_out = self._sizes(f"{p}_window_sparsity_out", len(WINDOW_OUT))

    def _sizes(self, fname, n):
        f = getattr(self.lib, fname)
        f.restype = ctypes.POINTER(ctypes.c_longlong)
        f.argtypes = [ctypes.c_longlong]
        out = []
        for i in range(n):
            sp = f(i)
            out.append((int(sp[0]), int(sp[1])))
        return out

    def default_params(self):
        prm = self.Params()
        getattr(self.lib, f"{self.prefix}_default_params")(ctypes.byref(prm))
        return prm

    def params(self, **values):
        """Default parameters with some fields replaced (numpy values, matrices column-major)."""
        prm = self.default_params()
        for k, v in values.items():
            field = getattr(prm, k)
            if isinstance(field, float):
                setattr(prm, k, float(v))
            else:
                flat = np.asarray(v, float).ravel(order="F")
                if flat.size > len(field):
                    raise ValueError(f"{k}: {flat.size} values, the C struct holds {len(field)}")
                for i, x in enumerate(flat):
                    field[i] = x
        return prm

    def filter(self, params) -> CFilter:
        return CFilter(self, params)

    def window_solve(self, **inputs) -> tuple[dict, int]:
        """The raw generated window solve; returns ``(outputs, flag)``."""
        keep, ins = [], (ctypes.c_void_p * len(WINDOW_IN))()
        for i, name in enumerate(WINDOW_IN):
            r, c = self._sizes_in[i]
            a = np.asarray(inputs[name], float)
            if a.size != r * c:
                raise ValueError(f"{name} must have {r * c} elements ({r}x{c}), got {a.size}")
            a = np.ascontiguousarray(a.reshape(r, c, order="F").ravel(order="F")
                                     if a.ndim == 2 else a.ravel())
            if a.size == 0:
                a = np.zeros(1)
            keep.append(a)
            ins[i] = a.ctypes.data
        outs, res = (ctypes.c_void_p * len(WINDOW_OUT))(), {}
        for i, name in enumerate(WINDOW_OUT):
            r, c = self._sizes_out[i]
            res[name] = np.zeros(max(1, r * c))
            outs[i] = res[name].ctypes.data
        flag = getattr(self.lib, f"{self.prefix}_window_solve")(self._raw, ins, outs)
        for i, name in enumerate(WINDOW_OUT):
            r, c = self._sizes_out[i]
            res[name] = res[name][:r * c].reshape(r, c, order="F")
        return res, int(flag)
