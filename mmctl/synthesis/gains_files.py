"""Gains files: the thesis's layout of a gain, the table of designs (CSV) and the
``[gains]`` table of a scenario (TOML).
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from mmctl.control.linear import zeta_gain_matrix
from mmctl.errors import MmctlInputError
from mmctl.synthesis.design import Design
from mmctl.synthesis.subsystems import _ZETA_TO_PAIRS

__all__ = ["DATAFRAME_COLUMNS", "thesis_layout", "designs_to_dataframe", "designs_to_numeric_frame", "gains_to_toml"]

#: The gain entries of :func:`designs_to_numeric_frame`, per subsystem (F_zeta row-major on
#: (y3, y4, y3_dot, y4_dot), as the 2x4 matrix of Eq. (3.22c)).
_GAIN_COLUMNS = {
    "xi": ("F_t", ("F_t_0", "F_t_1")),
    "tangential": ("F_k", ("F_k_0", "F_k_1")),
    "tangential-velocity": ("F_k", ("F_k_0",)),
    "zeta": ("F_zeta", tuple(f"F_zeta_{i}_{j}" for i in range(2) for j in range(4))),
}
#: Most closed-loop poles of one subsystem (zeta: 4).
_MAX_POLES = 4


#: Columns of :func:`designs_to_dataframe` (and of the CSV written by ``mmctl gains``).
DATAFRAME_COLUMNS = (
    "subsystem", "method", "gains", "poles", "damping", "wn", "settling_time",
    "gm", "pm", "delay_margin", "disk_margin", "peak_input", "wc",
)


def _fmt_number(x) -> str:
    x = complex(x)
    if x.imag == 0:
        return f"{x.real:.6g}"
    return f"{x.real:.6g}{x.imag:+.6g}j"


def _fmt_list(values) -> str:
    return "[" + ", ".join(_fmt_number(x) for x in np.asarray(values).reshape(-1)) + "]"


def _fmt_matrix(M: np.ndarray) -> str:
    rows = ["  ".join(_fmt_number(0.0 if abs(x) < 1e-12 * max(1.0, np.abs(M).max()) else x) for x in row) for row in M]
    return "[" + "; ".join(rows) + "]"


def _pair_symmetric(K: np.ndarray) -> np.ndarray | None:
    """``[k0, k1]`` if the 2x4 ``K`` on zeta = (y3, y4, y3', y4') is the per-pair form."""
    k = np.array([K[0, 0], K[0, 2]])
    tol = 1e-9 * max(1.0, np.abs(K).max())
    return k if np.allclose(K, zeta_gain_matrix(k), rtol=0, atol=tol) else None


def thesis_layout(design: Design) -> str:
    """The gain as the thesis prints it (with its signs), e.g. ``F_t = [-25  -10]``.

    ``F_zeta`` is printed on the pairs :math:`(y_3, \\dot y_3, y_4, \\dot y_4)`, as in
    Sec. 3.3 ("[9 6 0 0; 0 0 9 6]", signs restored), whatever the design's structure.
    """
    K = design.K
    if design.subsystem == "xi":
        return f"F_t = {_fmt_matrix(K)}"
    if design.subsystem == "tangential":
        return f"F_k = {_fmt_matrix(K)}"
    if design.subsystem == "tangential-velocity":
        return f"F_k = {_fmt_number(K[0, 0])}"
    return f"F_zeta = {_fmt_matrix(K[:, list(_ZETA_TO_PAIRS)])} on (y3, y3_dot, y4, y4_dot)"


def designs_to_dataframe(designs) -> pd.DataFrame:
    """One row per design, columns :data:`DATAFRAME_COLUMNS`.

    ``gains`` is :func:`thesis_layout`; ``poles``, ``damping`` and ``wn`` are
    ``[a, b, ...]`` strings; the figures are floats (``pm`` in degrees,
    ``delay_margin`` and ``settling_time`` in seconds, ``gm`` a factor, ``disk_margin``
    the balanced :math:`\\alpha_{max}`, ``wc`` in rad/s).
    """
    rows = []
    for d in designs:
        rows.append({
            "subsystem": d.subsystem,
            "method": d.method,
            "gains": thesis_layout(d),
            "poles": _fmt_list(d.poles),
            "damping": _fmt_list(np.round(d.damping, 6)),
            "wn": _fmt_list(d.wn),
            "settling_time": d.settling_time,
            "gm": d.gm,
            "pm": d.pm,
            "delay_margin": d.delay_margin,
            "disk_margin": d.disk_margin,
            "peak_input": d.peak_input,
            "wc": d.wc,
        })
    return pd.DataFrame(rows, columns=list(DATAFRAME_COLUMNS))


def _toml_float(x: float) -> str:
    x = float(f"{float(x):.12g}")
    if x == 0:
        x = 0.0
    return repr(x)


def _toml_array(values) -> str:
    values = np.asarray(values, dtype=float)
    if values.ndim == 2:
        return "[" + ", ".join(_toml_array(row) for row in values) + "]"
    return "[" + ", ".join(_toml_float(x) for x in values) + "]"


def gains_to_toml(designs) -> str:
    """A ``[gains]`` table for a scenario from designs of ``xi``, the tangential subsystem
    and ``zeta``.

    Parameters
    ----------
    designs : iterable of Design
        At most one design per gain (``F_t``, ``F_k``, ``F_zeta``).

    Returns
    -------
    str
        TOML with ``F_t`` (2 entries), ``F_k`` (2 entries, or 1 for velocity tracking),
        ``F_zeta`` (``[k0, k1]`` per pair when the design is pair-symmetric, else the 2x4
        matrix on :math:`\\zeta = (y_3, y_4, \\dot y_3, \\dot y_4)`) with their signs, and
        ``allow_unstable = true`` if a design is not stable.  Comment lines record the
        method and poles of each design.  The table loads into
        :class:`mmctl.control.linear.Gains` (``Gains(**tomllib.loads(text)["gains"])``).
    """
    slots = {"xi": "F_t", "tangential": "F_k", "tangential-velocity": "F_k", "zeta": "F_zeta"}
    table, comments, unstable = {}, [], False
    for d in designs:
        key = slots[d.subsystem]
        if key in table:
            raise MmctlInputError("designs", f"two designs for {key}; give one per gain")
        if d.subsystem == "zeta":
            k = _pair_symmetric(d.K)
            table[key] = _toml_array(k) if k is not None else _toml_array(np.where(np.abs(d.K) < 1e-12 * max(1.0, np.abs(d.K).max()), 0.0, d.K))
        else:
            table[key] = _toml_array(d.K.reshape(-1))
        comments.append(f"# {key} ({d.subsystem}, {d.method}): poles {', '.join(_fmt_number(p) for p in d.poles)}")
        unstable |= not d.stable
    lines = [
        "# Gains from `mmctl gains`, as they enter v = K x (signs included: the thesis prints them",
        "# without). F_zeta: [k0, k1] per pair (y3, y3_dot), (y4, y4_dot), or 2x4 on (y3, y4, y3_dot, y4_dot).",
        *comments,
        "[gains]",
        *[f"{key} = {table[key]}" for key in ("F_t", "F_k", "F_zeta") if key in table],
    ]
    if unstable:
        lines.append("allow_unstable = true")
    return "\n".join(lines) + "\n"


def designs_to_numeric_frame(designs) -> pd.DataFrame:
    """One row per design, every vector entry in its own numeric column (``gains.csv``).

    Columns: ``subsystem, method, gains`` (the thesis layout, a label), the gain entries
    ``F_t_0, F_t_1, F_k_0, F_k_1, F_zeta_0_0 .. F_zeta_1_3`` (empty where a row's subsystem
    has no such entry), ``pole_{i}_real, pole_{i}_imag, damping_{i}, wn_{i}`` for
    ``i < 4``, then ``settling_time, gm, pm, delay_margin, disk_margin, peak_input, wc``.
    Units: :mod:`mmctl.columns`.

    Examples
    --------
    >>> from mmctl.synthesis import place_poles
    >>> df = designs_to_numeric_frame([place_poles("xi", [-5, -5])])
    >>> df[["F_t_0", "F_t_1", "pole_0_real", "pole_1_real"]].iloc[0].tolist()
    [-25.0, -10.0, -5.0, -5.0]
    """
    gain_cols = list(dict.fromkeys(c for _, cols in _GAIN_COLUMNS.values() for c in cols))
    pole_cols = [f"{k}_{i}" if k in ("damping", "wn") else f"pole_{i}_{k}" for i in range(_MAX_POLES)
                 for k in ("real", "imag", "damping", "wn")]
    scalars = ["settling_time", "gm", "pm", "delay_margin", "disk_margin", "peak_input", "wc"]
    rows = []
    for d in designs:
        row = {"subsystem": d.subsystem, "method": d.method, "gains": thesis_layout(d)}
        entries = np.asarray(d.K, dtype=float).reshape(-1)
        for col, value in zip(_GAIN_COLUMNS[d.subsystem][1], entries):
            row[col] = float(value)
        poles = np.asarray(d.poles, dtype=complex).reshape(-1)
        damping = np.asarray(d.damping, dtype=float).reshape(-1)
        wn = np.asarray(d.wn, dtype=float).reshape(-1)
        for i in range(min(len(poles), _MAX_POLES)):
            row[f"pole_{i}_real"], row[f"pole_{i}_imag"] = float(poles[i].real), float(poles[i].imag)
            row[f"damping_{i}"], row[f"wn_{i}"] = float(damping[i]), float(wn[i])
        for k in scalars:
            row[k] = float(getattr(d, k))
        rows.append(row)
    return pd.DataFrame(rows, columns=["subsystem", "method", "gains", *gain_cols, *pole_cols, *scalars])
