"""C99 code of the digital regulators, for a microcontroller or a real-time target.

:func:`export_c` writes ``NAME.h`` and ``NAME.c`` for a configured
:class:`~polyctl.regulator.DigitalSTR` or :class:`~polyctl.regulator.DigitalPhysical`:

.. code-block:: c

    typedef struct { ... } NAME_state;                      /* fixed size, no pointers */
    void NAME_init(NAME_state *s);                          /* a fresh regulator */
    void NAME_reset(NAME_state *s);                         /* as reset() */
    NAME_real NAME_step(NAME_state *s, NAME_real y_measured, NAME_real r);  /* NaN: dropout */

``NAME_real`` is ``double`` or ``float`` (``precision="single"``). The per-sample arithmetic of
the self-tuning regulator is translated from the scalar kernels the Python regulator runs
(:mod:`polyctl.compiled`: the measured sample, every estimator method, the dead zone, the
excitation monitor, leakage, covariance resetting, the outlier gate, the law with its signed
floors and anti-windup) by :mod:`polyctl.codegen.translate`; the bookkeeping of
:meth:`DigitalSTR.step <polyctl.regulator.DigitalSTR.step>` (scaling, dropouts and rejected
samples, the recovery counter, the counters) is a short hand-written wrapper. Every setting is
baked in as a named constant, with the settings it came from in a comment block.

The C uses no dynamic memory, no recursion and no global mutable state; it includes only
``<math.h>``, ``<stdint.h>``, ``<stdbool.h>`` and ``<string.h>``.

:func:`describe` gives the same generator's input as plain data, which :func:`save_settings`
writes as JSON for ``polyctl export-c settings.json --out DIR``.
"""

from __future__ import annotations

import json
import math
import pathlib
import re

import numpy as np

from .. import compiled
from ..regulator import kernels as K
from ..regulator import physical as phys
from ..regulator import supervisor_kernels as sk
from ..regulator.digital import Y_MAX_SCALED, DigitalPhysical, DigitalSTR
from ..regulator.estimators import AUX_NAMES, EST_CONSTANTS
from ..regulator.supervisor import _GRACE as _SUP_GRACE
from ..regulator.supervisor import FALLBACK_CROSSOVER, Supervisor
from . import translate
from .translate import KernelSpec, Translator

__all__ = ["export_c", "describe", "save_settings", "load_settings", "generate", "default_name",
           "PRECISIONS",
           "FORMAT", "translate"]

#: Precisions of the generated code.
PRECISIONS = ("double", "single")
#: The format tag of :func:`describe`'s data (and of the JSON of :func:`save_settings`).
FORMAT = "polyctl-codegen/1"

_IDENT = re.compile(r"^[A-Za-z][A-Za-z0-9_]{0,30}$")

_GATE_NAMES = compiled.entry_names(compiled.GATE_CONSTANTS)


def _jsonable(v):
    """Floats as JSON numbers, non-finite ones as the strings "inf", "-inf"."""
    if isinstance(v, (list, tuple, np.ndarray)):
        return [_jsonable(x) for x in v]
    if isinstance(v, (bool, np.bool_)):
        return bool(v)
    if isinstance(v, (int, np.integer)):
        return int(v)
    if isinstance(v, (float, np.floating)):
        v = float(v)
        return v if math.isfinite(v) else ("inf" if v > 0 else "-inf")
    return v


def _unjson(v):
    if isinstance(v, list):
        return [_unjson(x) for x in v]
    if isinstance(v, dict):
        return {k: _unjson(x) for k, x in v.items()}
    if v in ("inf", "-inf"):
        return float(v)
    return v


def _settings_text(st) -> dict:
    """The settings of an STR as short strings, for the comment block."""
    out = {}
    for f in st.__dataclass_fields__:
        v = getattr(st, f)
        if f in ("rls", "kalman", "gradient", "gate"):  # nested settings: one line per field
            for g in (v.__dataclass_fields__ if v is not None else ()):
                out[f"{f}.{g}"] = str(getattr(v, g))
            continue
        if f == "reference_model":
            v = f"num={np.ravel(v.num[0][0]).tolist()} den={np.ravel(v.den[0][0]).tolist()}"
        elif isinstance(v, np.ndarray):
            v = np.asarray(v).tolist()
        out[f] = str(v)
    return out


def describe(regulator) -> dict:
    """The generator's input for a regulator: its kind, its constants and its settings, as plain
    data (JSON-able).

    Parameters
    ----------
    regulator : DigitalSTR or DigitalPhysical
        A configured regulator (its current ``enabled`` is the generated one's initial value).

    Returns
    -------
    dict
        ``{"format": FORMAT, "kind": "str" | "physical", ...}``: the constant vectors of the
        regulator in the layouts of :mod:`polyctl.compiled`, the initial states and the settings
        as text (for the comment block of the C source).

    Raises
    ------
    TypeError
        ``regulator`` not a DigitalSTR or DigitalPhysical.

    Examples
    --------
    >>> d = pc.DigitalSTR(pc.ActuatorParams.paper(), dt=1e-3, backend="numpy")
    >>> desc = pc.codegen.describe(d)
    >>> desc["kind"], len(desc["c"]), desc["settings"]["estimator"]
    ('str', 45, 'rls')
    >>> desc["c"][pc.compiled.DIGITAL_CONSTANTS["dt"]]
    [0.001]
    """
    if isinstance(regulator, DigitalSTR):
        return _describe_str(regulator)
    if isinstance(regulator, DigitalPhysical):
        return _describe_physical(regulator)
    if isinstance(regulator, Supervisor):
        return _describe_supervisor(regulator)
    raise TypeError(f"regulator must be a DigitalSTR, a DigitalPhysical or a Supervisor of one, got "
                    f"{type(regulator).__name__}")


def _describe_str(d: DigitalSTR) -> dict:
    st = d.settings
    settings = _settings_text(st)
    settings.update(dt=repr(d.dt), dropout=d.dropout, recovery=repr(d.recovery),
                    adapt=str(d.adapt), noise_std=repr(d.noise_std))
    return {
        "format": FORMAT, "kind": "str", "dt": d.dt,
        "settings": settings,
        "c": _jsonable(d._cvec), "ec": _jsonable(d._ec),
        "gc": _jsonable(d._gc if d._gated else d._gc_off),
        "theta0": _jsonable(st.scaled(st.theta0)), "P0": _jsonable(st.p0 * np.eye(4)),
        "aux0": _jsonable(d._est.pack_aux(d._est.initial_aux(), 1)[0]),
        "gs0": _jsonable(K.gate_initial(d._gate_prior)),
        "y_scale": d._ys, "y_max_scaled": Y_MAX_SCALED, "n_recovery": int(d._n_recovery),
        "dropout_predict": d.dropout == "predict", "adapt": bool(d.adapt),
        "enabled": bool(d.enabled),
    }


def _describe_physical(d: DigitalPhysical) -> dict:
    st = d.settings
    settings = {}
    for f in st.__dataclass_fields__:
        v = getattr(st, f)
        v = np.asarray(v).tolist() if isinstance(v, np.ndarray) else v
        text = str(v)
        settings[f] = text if len(text) <= 160 else text[:157] + "..."
    settings.update(dt=repr(d.dt), outlier_gate=repr(float(d._gc[0])),
                    noise_std=repr(d.noise_std))
    L = compiled.physical_constants_layout(st.n_modes, st.known_order)
    names = [""] * L["size"]
    for key, sl in L.items():
        if isinstance(sl, slice):
            for k in range(sl.start, sl.stop):
                names[k] = key if sl.stop - sl.start == 1 else f"{key}[{k - sl.start}]"
    return {
        "format": FORMAT, "kind": "physical", "dt": d.dt, "settings": settings,
        "n_modes": int(st.n_modes), "c": _jsonable(d._c), "c_names": names,
        "gc": _jsonable(d._gc if d._gated else np.zeros_like(d._gc)),
        "x0": _jsonable(phys.initial_state(st)), "gs0": _jsonable(K.gate_initial(d._gate_prior)),
        "r_max": d._r_max,
        "scratch_shape": list(compiled.physical_scratch(st.n_modes).shape),
    }


def save_settings(regulator, path) -> pathlib.Path:
    """Write :func:`describe` of a regulator as JSON, for ``polyctl export-c``.

    Parameters
    ----------
    regulator : DigitalSTR or DigitalPhysical
        The configured regulator (e.g. the one tuned in a notebook).
    path : str or path-like
        The JSON file to write (its folder made if missing).

    Returns
    -------
    pathlib.Path
        ``path``.

    Raises
    ------
    TypeError
        ``regulator`` not a DigitalSTR or DigitalPhysical.

    Examples
    --------
    >>> import tempfile, os
    >>> d = pc.DigitalSTR(pc.ActuatorParams.paper(), dt=1e-3, backend="numpy")
    >>> path = pc.codegen.save_settings(d, os.path.join(tempfile.mkdtemp(), "str.json"))
    >>> pc.codegen.load_settings(path)["kind"]
    'str'
    """
    desc = describe(regulator)
    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(desc, indent=1, allow_nan=False) + "\n")
    return path


def load_settings(path) -> dict:
    """Read the JSON of :func:`save_settings` back (non-finite numbers restored).

    Parameters
    ----------
    path : str or path-like
        A file :func:`save_settings` wrote.

    Returns
    -------
    dict
        The data of :func:`describe`.

    Raises
    ------
    ValueError
        A file that is not of this :data:`FORMAT`.

    Examples
    --------
    See :func:`save_settings`.

    >>> pc.codegen.FORMAT
    'polyctl-codegen/1'
    """
    path = pathlib.Path(path)
    try:
        desc = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path}: not JSON ({exc})") from None
    if not isinstance(desc, dict) or desc.get("format") != FORMAT:
        raise ValueError(f"{path}: not a polyctl code-generation file (format "
                         f"{desc.get('format') if isinstance(desc, dict) else None!r}, "
                         f"expected {FORMAT!r}); write one with polyctl.codegen.save_settings")
    return {k: _unjson(v) for k, v in desc.items()}


def default_name(desc: dict) -> str:
    """The default prefix of the C names for :func:`describe`'s data.

    Parameters
    ----------
    desc : dict
        :func:`describe` of a regulator.

    Returns
    -------
    str
        ``"polyctl_str"`` for a DigitalSTR, ``"polyctl_phys"`` for a DigitalPhysical.

    Examples
    --------
    >>> pc.codegen.default_name({"kind": "physical"})
    'polyctl_phys'
    """
    if desc.get("kind") == "supervisor":
        return default_name(desc.get("inner", {}))
    return "polyctl_phys" if desc.get("kind") == "physical" else "polyctl_str"


def _check_name_precision(name, precision):
    if not isinstance(name, str) or not _IDENT.match(name):
        raise ValueError(f"name must be a C identifier of 1 to 31 characters starting with a "
                         f"letter, got {name!r}")
    if precision not in PRECISIONS:
        raise ValueError(f"precision must be one of {list(PRECISIONS)}, got {precision!r}")


def generate(desc: dict, name: str | None = None, precision: str = "double"
             ) -> tuple[str, str]:
    """The header and the source for :func:`describe`'s data, as strings.

    Parameters
    ----------
    desc : dict
        :func:`describe` of a regulator, or :func:`load_settings` of its JSON.
    name : str, optional
        Prefix of every C name (a C identifier); None is :func:`default_name`.
    precision : {"double", "single"}
        The floating-point type of the generated code.

    Returns
    -------
    tuple of str
        ``(header, source)``.

    Raises
    ------
    ValueError
        A bad ``name``, ``precision`` or ``desc``.

    Examples
    --------
    >>> d = pc.DigitalSTR(pc.ActuatorParams.paper(), dt=1e-3, backend="numpy")
    >>> h, c = pc.codegen.generate(pc.codegen.describe(d), "str1", "single")
    >>> "float str1_step(str1_state *s" in h.replace("str1_real", "float")
    True
    """
    if not isinstance(desc, dict) or desc.get("format") != FORMAT:
        raise ValueError(f"desc must be the data of polyctl.codegen.describe (format {FORMAT!r})")
    name = default_name(desc) if name is None else name
    _check_name_precision(name, precision)
    if desc["kind"] == "str":
        return _generate_str(desc, name, precision == "single")
    if desc["kind"] == "physical":
        return _generate_physical(desc, name, precision == "single")
    if desc["kind"] == "supervisor":
        return _generate_supervisor(desc, name, precision == "single")
    raise ValueError(f"desc['kind'] must be 'str', 'physical' or 'supervisor', got "
                     f"{desc['kind']!r}")


def export_c(regulator, out_dir, name: str | None = None, precision: str = "double"
             ) -> tuple[pathlib.Path, pathlib.Path]:
    """Write ``NAME.h`` and ``NAME.c`` for a configured regulator into ``out_dir``.

    Parameters
    ----------
    regulator : DigitalSTR, DigitalPhysical or dict
        The regulator, or :func:`describe`'s (or :func:`load_settings`') data of one.
    out_dir : str or path-like
        Directory to write into (made if missing).
    name : str, optional
        Prefix of every C name and the file names (a C identifier); None is
        :func:`default_name`: ``"polyctl_str"`` or ``"polyctl_phys"``.
    precision : {"double", "single"}
        ``double`` or ``float`` arithmetic (literals and math functions to match).

    Returns
    -------
    tuple of pathlib.Path
        The header and the source written.

    Raises
    ------
    TypeError
        ``regulator`` of another type.
    ValueError
        A bad ``name`` or ``precision``.

    Examples
    --------
    >>> import tempfile
    >>> d = pc.DigitalSTR(pc.ActuatorParams.paper(), dt=1e-3, backend="numpy")
    >>> h, c = pc.codegen.export_c(d, tempfile.mkdtemp(), name="polyctl_str", precision="double")
    >>> h.name, c.name
    ('polyctl_str.h', 'polyctl_str.c')
    """
    desc = regulator if isinstance(regulator, dict) else describe(regulator)
    name = default_name(desc) if name is None else name
    _check_name_precision(name, precision)
    header, source = generate(desc, name, precision)
    out = pathlib.Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    h = out / f"{name}.h"
    c = out / f"{name}.c"
    h.write_text(header)
    c.write_text(source)
    return h, c


# -- the self-tuning regulator ---------------------------------------------------------------------
def _str_kernels() -> list[KernelSpec]:
    """The scalar kernels of :class:`DigitalSTR`'s measured sample, callees first."""
    A = ("arr", None)
    M = ("mat", 4, 4)
    r, b, i = "real", "bool", "int"
    return [
        KernelSpec(compiled._gate, {"d": r, "gs": A, "gc": A}),
        KernelSpec(compiled._dead_zone_factor, {"e": r, "dz": r}),
        KernelSpec(compiled._monitor, {"ec": A, "phi": A, "aux": A}),
        KernelSpec(compiled._predict, {"wy0": r, "wy1": r, "wv0": r, "wv1": r, "th": A, "l1": r,
                                       "l2": r}),
        KernelSpec(compiled._signed_floor, {"x": r, "floor": r}),
        KernelSpec(compiled._law_output, {"xc": r, "rn": r, "yf": r, "th": A, "am1": r,
                                          "bm1": r, "b1min": r, "vlim": r}),
        KernelSpec(compiled._law_state, {"xc": r, "rn": r, "yf": r, "th": A, "V": r, "Va": r,
                                         "dt": r, "am2": r, "bm2": r, "b1min": r, "b2min": r,
                                         "vclamp": r}),
        KernelSpec(compiled._law, {"xc": r, "rn": r, "yf": r, "th": A, "dt": r, "am1": r,
                                   "am2": r, "bm1": r, "bm2": r, "b1min": r, "b2min": r,
                                   "vlim": r, "vclamp": r}),
        KernelSpec(compiled._estimate, {
            "ec": A, "th": A, "P": M, "phi": A, "z": r, "dt": r, "lo": A, "up": A, "beta": r,
            "pmax": r, "normalize": b, "dz": r, "aux": A, "thn": A, "Pn": M, "Pphi": A, "Rm": M}),
        KernelSpec(compiled._digital_prediction, {
            "c": A, "m0": r, "m1": r, "m2": r, "yp": r, "started": b, "wv0": r, "wv1": r,
            "th": A}),
        KernelSpec(compiled._digital_law, {"c": A, "xc": r, "rn": r, "yf": r, "th": A}),
        KernelSpec(compiled._digital_voltage_filter, {"c": A, "wv0": r, "wv1": r, "Va": r}),
        KernelSpec(compiled._digital_measured, {
            "c": A, "m0": r, "m1": r, "m2": r, "yp": r, "started": b, "yn": r, "rn": r,
            "wv0": r, "wv1": r, "xc": r, "th": A, "P": M, "adapt": i, "thn": A, "Pn": M,
            "ec": A, "aux": A, "gs": A, "gc": A}),
    ]


def _array(tr: Translator, cname: str, values, names=None, per_line: int = 3) -> str:
    """A ``static const`` array with one named, commented entry per element."""
    vals = [float(v) for v in np.ravel(values)]
    lines = []
    for k, v in enumerate(vals):
        label = names[k] if names is not None and k < len(names) else str(k)
        lines.append(f"    {tr.lit(v)}, /* [{k}] {label} */")
    return f"static const real {cname}[{len(vals)}] = {{\n" + "\n".join(lines) + "\n};"


def _comment_block(desc: dict, title: str) -> str:
    from_ = "\n".join(f" *   {k} = {v}".replace("*/", "* /") for k, v in desc["settings"].items())
    return (f"/*\n * {title}\n *\n * Generated by polyctl.codegen ({FORMAT}); do not edit: generate it "
            f"again from the\n * regulator's settings. The constants below come from these settings:"
            f"\n *\n{from_}\n */")


_STR_HEADER = """\
{banner}
#ifndef {guard}
#define {guard}

#include <stdbool.h>
#include <stdint.h>

typedef {ctype} {name}_real;

/* The whole state of one regulator: fixed size, no pointers. Scaled units (y / y_scale) except
   where a unit is given. */
typedef struct {{
    {name}_real m[3];       /* output filter: low-pass, wy0, wy1 */
    {name}_real wv[2];      /* regressor filter of the voltage */
    {name}_real xc;         /* the law's state */
    {name}_real y_prev;     /* last (filtered or measured) output */
    {name}_real theta[4];   /* estimates a1, a2, b1, b2 (scaled) */
    {name}_real P[4][4];    /* covariance (scaled) */
    {name}_real aux[{n_aux}];     /* reset counter, excitation, excitation monitor R (4 x 4) */
    {name}_real gs[3];      /* outlier gate: S, W, rejections in a row */
    {name}_real last_error; /* prediction error of the last update [m] */
    {name}_real last_V_cmd; /* voltage before the limit [V] */
    {name}_real last_V;     /* the last voltage returned [V] */
    uint32_t dropouts;      /* samples treated as dropouts since the last reset */
    uint32_t rejected;      /* finite samples rejected since the last reset */
    int32_t recovery_left;  /* samples the estimator stays paused (dropout "hold") */
    bool started;           /* a sample has been seen */
    bool enabled;           /* the estimator adapts (false: frozen); reset leaves it */
    bool last_rejected;     /* the last sample was rejected */
    bool saturated;         /* the last output was limited */
    bool bad_reference;     /* the last r was not finite or out of range: nothing changed */
}} {name}_state;

/* Sample time [s] and output scale [m] the regulator was generated for. */
#define {NAME}_DT {dt}
#define {NAME}_Y_SCALE {y_scale}

/* The state of a fresh regulator (enabled as generated). */
void {name}_init({name}_state *s);
/* As DigitalSTR.reset(): initial estimates, covariance and filters; counters cleared. */
void {name}_reset({name}_state *s);
/* One sample: measured displacement y_measured [m] (NaN or inf: a dropout) and reference r [m]
   -> the voltage [V] to apply and hold for the next sample. A non-finite r, or one beyond the
   regulator's range, changes nothing: the last voltage is returned and bad_reference set. */
{name}_real {name}_step({name}_state *s, {name}_real y_measured, {name}_real r);
/* sizeof({name}_state) [bytes]. */
uint32_t {name}_state_bytes(void);

#endif /* {guard} */
"""

_STR_WRAPPER = """\
void {p}_reset({p}_state *s)
{{
    bool enabled = s->enabled;
    (void)memset(s, 0, sizeof(*s));
    s->enabled = enabled;
    (void)memcpy(s->theta, {P}_THETA0, sizeof(s->theta));
    for (int i = 0; i < 4; ++i) {{
        for (int q = 0; q < 4; ++q) {{
            s->P[i][q] = {P}_P0[(4 * i) + q];
        }}
    }}
    (void)memcpy(s->aux, {P}_AUX0, sizeof(s->aux));
    (void)memcpy(s->gs, {P}_GS0, sizeof(s->gs));
}}

void {p}_init({p}_state *s)
{{
    (void)memset(s, 0, sizeof(*s));
    s->enabled = {P}_ENABLED;
    {p}_reset(s);
}}

uint32_t {p}_state_bytes(void)
{{
    return (uint32_t)sizeof({p}_state);
}}

/* DigitalSTR._finish: the law's state, the voltage's regressor filter, the flags. */
static real {p}_finish({p}_state *s, real V, real Va, real xc)
{{
    real ret[2];
    s->xc = xc;
    {p}_digital_voltage_filter({P}_C, s->wv[0], s->wv[1], Va, ret);
    s->wv[0] = ret[0];
    s->wv[1] = ret[1];
    s->saturated = (Va != V);
    s->last_V_cmd = V;
    s->last_V = Va;
    return Va;
}}

/* DigitalSTR._missing: a dropout (or a rejected sample, dropout false). */
static real {p}_missing({p}_state *s, real rn, bool dropout)
{{
    real pr[4];
    real law[3];
    real yf;
    if (dropout) {{
        s->dropouts += 1U;
    }}
    {p}_digital_prediction({P}_C, s->m[0], s->m[1], s->m[2], s->y_prev, s->started, s->wv[0],
                       s->wv[1], s->theta, pr);
    yf = pr[0];
    s->started = true;
    if ({P}_DROPOUT_PREDICT) {{
        if (isfinite(yf) == 0) {{
            yf = pr[3];
        }}
    }} else {{
        yf = pr[3];
        s->recovery_left = {P}_N_RECOVERY;
    }}
    s->m[0] = yf;
    s->m[1] = pr[1];
    s->m[2] = pr[2];
    s->y_prev = yf;
    {p}_digital_law({P}_C, s->xc, rn, yf, s->theta, law);
    if (isfinite(law[0] + law[2]) == 0) {{
        law[0] = {zero};
        law[1] = {zero};
        law[2] = s->xc;
    }}
    return {p}_finish(s, law[0], law[1], law[2]);
}}

/* DigitalSTR._measured_compiled: false (nothing changed but the gate) if the sample is
   rejected or the update would not be finite. */
static bool {p}_measured({p}_state *s, real yn, real rn, real *Va)
{{
    bool recovering = s->recovery_left > 0;
    int mode = 0;
    real auxn[{n_aux}];
    real thn[4];
    real Pn[4][4];
    real o[10];
    if ({P}_ADAPT && !recovering) {{
        mode = s->enabled ? 2 : 1;
    }}
    (void)memcpy(auxn, s->aux, sizeof(auxn));
    {p}_digital_measured({P}_C, s->m[0], s->m[1], s->m[2], s->y_prev, s->started, yn, rn,
                     s->wv[0], s->wv[1], s->xc, s->theta, s->P, mode, thn, Pn, {P}_EC, auxn,
                     s->gs, {P}_GC, o);
    if ((o[9] != {zero}) || (isfinite(o[4] + o[6] + o[3]) == 0)) {{
        return false;
    }}
    (void)memcpy(s->aux, auxn, sizeof(s->aux));
    s->m[0] = o[0];
    s->m[1] = o[1];
    s->m[2] = o[2];
    s->y_prev = yn;
    s->started = true;
    if (recovering) {{
        s->recovery_left -= 1;
    }}
    (void)memcpy(s->theta, thn, sizeof(s->theta));
    (void)memcpy(s->P, Pn, sizeof(s->P));
    s->last_error = o[3] * {P}_Y_SCALE;
    s->xc = o[6];
    s->wv[0] = o[7];
    s->wv[1] = o[8];
    s->saturated = (o[5] != o[4]);
    s->last_V_cmd = o[4];
    s->last_V = o[5];
    *Va = o[5];
    return true;
}}

real {p}_step({p}_state *s, real y_measured, real r)
{{
    real rn;
    real Va = {zero};
    if ((isfinite(r) == 0) || ({fabs}(r) > ({P}_Y_MAX * {P}_Y_SCALE))) {{
        s->bad_reference = true;
        return s->last_V;
    }}
    s->bad_reference = false;
    rn = r / {P}_Y_SCALE;
    s->last_rejected = false;
    if (isfinite(y_measured) != 0) {{
        real yn = y_measured / {P}_Y_SCALE;
        if (((-{P}_Y_MAX) <= yn) && (yn <= {P}_Y_MAX)) {{
            if ({p}_measured(s, yn, rn, &Va)) {{
                return Va;
            }}
        }}
        s->rejected += 1U;
        s->last_rejected = true;
        return {p}_missing(s, rn, false);
    }}
    return {p}_missing(s, rn, true);
}}
"""


def _generate_str(desc: dict, name: str, single: bool) -> tuple[str, str]:
    tr = Translator(name, single)
    kernels = [tr.add(spec) for spec in _str_kernels()]
    P = name.upper()
    banner = _comment_block(desc, f"{name}: the sampled self-tuning regulator of polyctl "
                                  f"(DigitalSTR), {'single' if single else 'double'} precision")
    header = _STR_HEADER.format(banner=banner, guard=f"{P}_H", name=name, NAME=P,
                                ctype="float" if single else "double", n_aux=len(AUX_NAMES),
                                dt=tr.lit(desc["dt"]), y_scale=tr.lit(desc["y_scale"]))
    est_names = list(EST_CONSTANTS)
    consts = "\n\n".join([
        "/* The measurement filter, the law and the limits (polyctl.compiled.DIGITAL_CONSTANTS) */",
        _array(tr, f"{P}_C", desc["c"], compiled.entry_names(compiled.DIGITAL_CONSTANTS)),
        "/* The estimator (polyctl.regulator.estimators.EST_CONSTANTS) */",
        _array(tr, f"{P}_EC", desc["ec"], est_names),
        "/* The outlier gate (polyctl.regulator.kernels.gate_constants; gate = 0: off) */",
        _array(tr, f"{P}_GC", desc["gc"], _GATE_NAMES),
        "/* Initial states: estimates (scaled), covariance, estimator aux, gate */",
        _array(tr, f"{P}_THETA0", desc["theta0"], ("a1", "a2", "b1", "b2")),
        _array(tr, f"{P}_P0", desc["P0"], [f"P{i}{j}" for i in range(4) for j in range(4)]),
        _array(tr, f"{P}_AUX0", desc["aux0"], AUX_NAMES),
        _array(tr, f"{P}_GS0", desc["gs0"], ("S", "W", "run")),
        f"static const real {P}_Y_MAX = {tr.lit(desc['y_max_scaled'])}; "
        f"/* output scales beyond which a sample is rejected */",
        f"#define {P}_N_RECOVERY {int(desc['n_recovery'])} /* samples paused after a held dropout */",
        f"#define {P}_DROPOUT_PREDICT {'true' if desc['dropout_predict'] else 'false'} "
        f"/* dropout: predict (true) or hold */",
        f"#define {P}_ADAPT {'true' if desc['adapt'] else 'false'} /* false: fixed controller */",
        f"#define {P}_ENABLED {'true' if desc.get('enabled', True) else 'false'} "
        f"/* the estimator's initial enabled */",
    ])
    wrapper = _STR_WRAPPER.format(p=name, P=P, n_aux=len(AUX_NAMES), zero=tr.lit(0.0),
                                  fabs=tr.fn("fabs"))
    source = "\n".join([
        banner, "", f'#include "{name}.h"', "", "#include <math.h>", "#include <stdbool.h>",
        "#include <stdint.h>", "#include <string.h>", "", f"typedef {name}_real real;", "",
        consts, "", tr.helpers(), "", "\n\n".join(kernels), "", wrapper])
    return header, source


def _physical_kernels(rows: int, cols: int) -> list[KernelSpec]:
    """The scalar kernels of :class:`DigitalPhysical`'s sample, callees first."""
    A = ("arr", None)
    S = ("mat", rows, cols)
    r, i = "real", "int"
    return [
        KernelSpec(compiled._gate, {"d": r, "gs": A, "gc": A}),
        KernelSpec(compiled._dead_zone_factor, {"e": r, "dz": r}),
        KernelSpec(compiled._psum_block, {"S": S, "row": i, "i0": i, "n": i}),
        KernelSpec(compiled._psum_part, {"S": S, "row": i, "i0": i, "n": i}),
        KernelSpec(compiled._psum, {"S": S, "row": i, "i0": i, "n": i}),
        KernelSpec(compiled._physical_solve, {"c": A, "n": i, "S": S, "k": r, "r": r, "g": r, "den": r,
                                              "y": r, "V": r}),
        KernelSpec(compiled._physical_step, {"c": A, "x": A, "r": r, "y": r, "xn": A, "S": S}),
        KernelSpec(compiled._physical_prediction, {"c": A, "x": A, "r": r}),
        KernelSpec(compiled._physical_sample, {"c": A, "x": A, "r": r, "y": r, "gs": A,
                                               "gc": A, "xn": A, "S": S}),
    ]


_PHYS_HEADER = """\
{banner}
#ifndef {guard}
#define {guard}

#include <stdbool.h>
#include <stdint.h>

typedef {ctype} {name}_real;

/* Terms of the controller's series and the length of its state vector. */
#define {NAME}_N_MODES {n_modes}
#define {NAME}_STATE_SIZE {size}

/* The whole state of one controller: fixed size, no pointers. x is the state vector of
   polyctl.regulator.physical.layout(N_MODES); gs the outlier gate's. */
typedef struct {{
    {name}_real x[{NAME}_STATE_SIZE];
    {name}_real gs[3];      /* outlier gate: S, W, rejections in a row */
    {name}_real last_V;     /* the last voltage returned [V] */
    uint32_t dropouts;      /* samples with a missing measurement since the last reset */
    uint32_t rejected;      /* samples rejected (gate, range) since the last reset */
    bool last_rejected;     /* the last sample was rejected */
    bool bad_reference;     /* the last r was not finite or out of range: nothing changed */
}} {name}_state;

/* Sample time [s] the controller was generated for. */
#define {NAME}_DT {dt}

/* The state of a fresh controller. */
void {name}_init({name}_state *s);
/* As DigitalPhysical.reset(). */
void {name}_reset({name}_state *s);
/* One sample: measured displacement y_measured [m] (NaN or inf: a dropout) and reference r [m]
   -> the voltage [V] to apply and hold for the next sample (0 when the update would not be
   finite: the last good state is kept). A non-finite r, or one beyond the range, changes
   nothing: the last voltage is returned and bad_reference set. The step needs about
   {stack} bytes of stack for its scratch. */
{name}_real {name}_step({name}_state *s, {name}_real y_measured, {name}_real r);
/* sizeof({name}_state) [bytes]. */
uint32_t {name}_state_bytes(void);

#endif /* {guard} */
"""

_PHYS_WRAPPER = """\
void {p}_reset({p}_state *s)
{{
    (void)memset(s, 0, sizeof(*s));
    (void)memcpy(s->x, {P}_X0, sizeof(s->x));
    (void)memcpy(s->gs, {P}_GS0, sizeof(s->gs));
}}

void {p}_init({p}_state *s)
{{
    {p}_reset(s);
}}

uint32_t {p}_state_bytes(void)
{{
    return (uint32_t)sizeof({p}_state);
}}

real {p}_step({p}_state *s, real y_measured, real r)
{{
    real xn[{P}_STATE_SIZE];
    real S[{rows}][{cols}];
    real o[3];
    real yv = y_measured;
    if ((isfinite(r) == 0) || ({fabs}(r) > {P}_R_MAX)) {{
        s->bad_reference = true;
        return s->last_V;
    }}
    s->bad_reference = false;
    s->last_rejected = false;
    if (isfinite(yv) == 0) {{
        s->dropouts += 1U;
        yv = NAN;
    }} else if ({fabs}(yv) > {P}_R_MAX) {{
        s->rejected += 1U;
        s->last_rejected = true;
        yv = NAN;
    }} else {{
        /* a measurement within the range */
    }}
    (void)memset(S, 0, sizeof(S));
    {p}_physical_sample({P}_C, s->x, r, yv, s->gs, {P}_GC, xn, S, o);
    if (o[2] != {zero}) {{
        s->rejected += 1U;
        s->last_rejected = true;
    }}
    s->last_V = o[0];
    return o[0];
}}
"""


def _generate_physical(desc: dict, name: str, single: bool) -> tuple[str, str]:
    rows, cols = (int(v) for v in desc["scratch_shape"])
    tr = Translator(name, single)
    kernels = [tr.add(spec) for spec in _physical_kernels(rows, cols)]
    P = name.upper()
    size = len(desc["x0"])
    nbytes = (4 if single else 8) * (size + rows * cols + 3)
    banner = _comment_block(desc, f"{name}: the sampled physical-model controller of polyctl "
                                  f"(DigitalPhysical), {'single' if single else 'double'} precision")
    header = _PHYS_HEADER.format(banner=banner, guard=f"{P}_H", name=name, NAME=P,
                                 ctype="float" if single else "double", n_modes=desc["n_modes"],
                                 size=size, dt=tr.lit(desc["dt"]), stack=nbytes)
    consts = "\n\n".join([
        "/* The constants of the step (polyctl.compiled.physical_constants_layout) */",
        _array(tr, f"{P}_C", desc["c"], desc.get("c_names")),
        "/* The outlier gate (polyctl.regulator.kernels.gate_constants; gate = 0: off) */",
        _array(tr, f"{P}_GC", desc["gc"], _GATE_NAMES),
        "/* Initial states: the controller (polyctl.regulator.physical.initial_state), the gate */",
        _array(tr, f"{P}_X0", desc["x0"]),
        _array(tr, f"{P}_GS0", desc["gs0"], ("S", "W", "run")),
        f"static const real {P}_R_MAX = {tr.lit(desc['r_max'])}; "
        f"/* [m] range of r and y (Y_MAX_SCALED output scales) */",
    ])
    wrapper = _PHYS_WRAPPER.format(p=name, P=P, rows=rows, cols=cols, zero=tr.lit(0.0),
                                   fabs=tr.fn("fabs"))
    source = "\n".join([
        banner, "", f'#include "{name}.h"', "", "#include <math.h>", "#include <stdbool.h>",
        "#include <stdint.h>", "#include <string.h>", "", f"typedef {name}_real real;", "",
        consts, "", tr.helpers(), "", "\n\n".join(kernels), "", wrapper])
    return header, source


# -- the supervisor --------------------------------------------------------------------------------
#: The fallback laws of a generated supervisor, by their code in ``NAME_LAWS``.
_LAW_CODES = {"inner": 0, "fixed": 1, "low_gain": 2, "zero": 3}


def _describe_supervisor(s: Supervisor) -> dict:
    for law in s.fallback:
        if not isinstance(law, str):
            raise TypeError(f"a generated supervisor runs the fallback laws 'fixed', 'low_gain' "
                            f"and 'zero' only, got the controller {type(law).__name__} in "
                            f"fallback={s.fallback!r}")
    if not isinstance(s.controller, (DigitalSTR, DigitalPhysical)):
        raise TypeError(f"regulator must supervise a DigitalSTR or a DigitalPhysical, got "
                        f"{type(s.controller).__name__}")
    inner = describe(s.controller)
    fixed = (describe(s._laws[s.fallback.index("fixed")]) if "fixed" in s.fallback else None)
    # one detector per stage, as Supervisor._fail makes them
    dcs = [s._detector_for(0.0, s.judges_divergence).constants]
    for law in s.fallback:
        dcs.append(s._detector_for(_SUP_GRACE.get(law, 2.0), law == "fixed").constants)
    num = np.ravel(s.reference_model.num[0][0]).tolist()
    den = np.ravel(s.reference_model.den[0][0]).tolist()
    settings = {"controller": s.name, "v_limit": repr(s.v_limit),
                "fallback": repr(s.fallback), "error_limit": repr(s.error_limit),
                "window": repr(s.window), "rms_limit": repr(s.rms_limit),
                "rms_window": repr(s.rms_window), "dc_gain": repr(s.dc_gain),
                "y_scale": repr(s.y_scale), "reference_model": f"num={num} den={den}",
                "effective_limit": repr(s.effective_limit)}
    if inner["kind"] == "str":
        r_max = float(inner["y_max_scaled"]) * float(inner["y_scale"])
    else:
        r_max = float(inner["r_max"])
    return {
        "format": FORMAT, "kind": "supervisor", "dt": s.dt, "settings": settings,
        "inner": inner, "fixed": fixed, "laws": list(s.fallback),
        "dc": _jsonable(dcs), "b": _jsonable(s._bp), "a": _jsonable(s._ap),
        "v_limit": _jsonable(s.v_limit),
        "lg_limit": _jsonable(s.effective_limit),
        "ki": (FALLBACK_CROSSOVER / s.dc_gain) if "low_gain" in s.fallback else 0.0,
        "r_max": r_max,
    }


def _supervisor_kernels() -> list[KernelSpec]:
    A = ("arr", None)
    r = "real"
    return [
        KernelSpec(sk.observe, {"dc": A, "ds": A, "sq": A, "sg": A, "e": r, "r": r, "V": r}),
        KernelSpec(sk.model_step, {"b": A, "a": A, "z": A, "nz": "int", "r": r}),
        KernelSpec(sk.low_gain_step, {"v": r, "dt": r, "ki": r, "r": r, "y": r, "lim": r}),
    ]


def _header_body(header: str, name: str) -> str:
    """A generated header without its guard and includes (for the supervisor's header)."""
    guard = f"{name.upper()}_H"
    keep = [line for line in header.splitlines()
            if line not in (f"#ifndef {guard}", f"#define {guard}", f"#endif /* {guard} */")
            and not line.startswith("#include")]
    return "\n".join(keep).strip("\n")


def _source_body(source: str, name: str) -> str:
    """A generated source after its ``typedef ... real;`` (the supervisor's source has one)."""
    return source.split(f"typedef {name}_real real;\n", 1)[1].strip("\n")


_SUP_HEADER = """\
{banner}
#ifndef {guard}
#define {guard}

#include <stdbool.h>
#include <stdint.h>

typedef {ctype} {name}_real;

{inner}

/* The supervisor (polyctl.regulator.Supervisor) around {name}_in{fixed_note}.

   Status codes ({name}_status, the law that runs):
{status_doc}
   Event kinds ({name}_event.kind; polyctl.regulator.supervisor.EVENT_KINDS):
     0 non_finite   the law returned a non-finite voltage
     1 divergence   |y - G_m r| above the error bound for the window
     2 saturation   at the limit, driving y away from G_m r (windup)
     3 limit_cycle  the command swings between both limits with a large RMS error
     4 limit        the first command limited to +-{NAME}_V_LIMIT
     5 fallback     the next law takes over from here on (status + 1) */
#define {NAME}_N_LAWS {n_laws}      /* fallback laws after the supervised one */
#define {NAME}_N_EVENTS {n_events}    /* events the ring keeps (the last ones) */
#define {NAME}_N_RMS {n_rms}     /* samples of the detector's rings (its RMS window) */

/* One event: the sample index since the last reset (time = sample * {NAME}_DT) and the kind. */
typedef struct {{
    int32_t sample;
    uint8_t kind;
}} {name}_event;

/* The whole state: the supervised regulator, the fixed fallback, the detector. */
typedef struct {{
    {name}_in_state inner;  /* the supervised regulator */
{fixed_field}    {name}_real zi[{nzi}];     /* delays of the reference model's filter G_m */
    {name}_real ds[{ds_size}];     /* the detector's state (polyctl.regulator.supervisor_kernels DS_*) */
    {name}_real sq[{NAME}_N_RMS];   /* ring of squared tracking errors [m^2] */
    {name}_real sg[{NAME}_N_RMS];   /* ring of signs of the limited command */
    {name}_real e;          /* the last measured tracking error y - G_m r [m] */
    {name}_real last_y;     /* the last measurement [m] */
    {name}_real v_int;      /* the low-gain law's integrator [V] */
    {name}_real last_V;     /* the last voltage returned [V] */
    int32_t k;              /* samples since the last reset */
    uint32_t n_events;      /* events since the last reset (the ring keeps N_EVENTS) */
    {name}_event events[{NAME}_N_EVENTS];
    uint8_t status;         /* the law that runs (status codes above) */
    bool limit_said;        /* the limit event was recorded */
    bool saturated;         /* the last command was limited */
    bool bad_reference;     /* the last r was not finite or out of range: nothing changed */
}} {name}_state;

#define {NAME}_DT {dt}
#define {NAME}_V_LIMIT {v_limit}
#define {NAME}_LG_LIMIT {lg_limit} /* the low-gain law's limit: the tighter of the two [V] */

/* A fresh supervised regulator. */
void {name}_init({name}_state *s);
/* As Supervisor.reset(): every law reset, no events, status 0. */
void {name}_reset({name}_state *s);
/* One sample: y_measured [m] (NaN or inf: a dropout) and r [m] -> the voltage [V] of the law
   that runs, within +-{NAME}_V_LIMIT. A non-finite r, or one beyond the range, changes nothing:
   the last voltage is returned and bad_reference set. */
{name}_real {name}_step({name}_state *s, {name}_real y_measured, {name}_real r);
/* The law that runs (status codes above). */
uint8_t {name}_status(const {name}_state *s);
/* Events since the last reset (the ring keeps the last N_EVENTS of them). */
uint32_t {name}_event_count(const {name}_state *s);
/* Event i since the last reset (0: the first) into *out; false if it is no longer in the ring
   (i < n_events - N_EVENTS) or not yet recorded. */
bool {name}_event_get(const {name}_state *s, uint32_t i, {name}_event *out);
/* sizeof({name}_state) [bytes]. */
uint32_t {name}_state_bytes(void);

#endif /* {guard} */
"""

_SUP_WRAPPER = """\
static void {p}_event_add({p}_state *s, uint8_t kind)
{{
    uint32_t slot = s->n_events % (uint32_t){P}_N_EVENTS;
    s->events[slot].sample = s->k;
    s->events[slot].kind = kind;
    s->n_events += 1U;
}}

/* A fresh detector for the law that runs (Supervisor._detector_for). */
static void {p}_detector_reset({p}_state *s)
{{
    (void)memset(s->ds, 0, sizeof(s->ds));
    (void)memset(s->sq, 0, sizeof(s->sq));
    (void)memset(s->sg, 0, sizeof(s->sg));
    s->ds[{ds_r_scale}] = {P}_DC[s->status][{dc_y_scale}];
}}

static void {p}_clear({p}_state *s)
{{
    (void)memset(s->zi, 0, sizeof(s->zi));
    (void)memset(s->events, 0, sizeof(s->events));
    s->e = {zero};
    s->last_y = {zero};
    s->v_int = {zero};
    s->last_V = {zero};
    s->k = 0;
    s->n_events = 0U;
    s->status = 0U;
    s->limit_said = false;
    s->saturated = false;
    s->bad_reference = false;
    {p}_detector_reset(s);
}}

void {p}_reset({p}_state *s)
{{
    {p}_in_reset(&s->inner);
{fixed_reset}    {p}_clear(s);
}}

void {p}_init({p}_state *s)
{{
    (void)memset(s, 0, sizeof(*s));
    {p}_in_init(&s->inner);
{fixed_init}    {p}_clear(s);
}}

uint32_t {p}_state_bytes(void)
{{
    return (uint32_t)sizeof({p}_state);
}}

uint8_t {p}_status(const {p}_state *s)
{{
    return s->status;
}}

uint32_t {p}_event_count(const {p}_state *s)
{{
    return s->n_events;
}}

bool {p}_event_get(const {p}_state *s, uint32_t i, {p}_event *out)
{{
    bool kept = (i < s->n_events) && ((s->n_events - i) <= (uint32_t){P}_N_EVENTS);
    if (kept) {{
        *out = s->events[i % (uint32_t){P}_N_EVENTS];
    }}
    return kept;
}}

/* Supervisor._fail: the event, and the next law (if any) with a fresh detector. */
static void {p}_fail({p}_state *s, int code)
{{
    {p}_event_add(s, {P}_KIND[code]);
    if (s->status < (uint8_t){P}_N_LAWS) {{
        s->status += 1U;
        {p}_event_add(s, 5U);
        s->v_int = {zero};
        {p}_detector_reset(s);
    }}
}}

/* Supervisor._law_step: the voltage of the law that runs; *rejected: its outlier gate rejected
   the sample. */
static real {p}_law_step({p}_state *s, real y_measured, real r, bool *rejected)
{{
    real V = {zero};
    uint8_t law = {P}_LAWS[s->status];
    *rejected = false;
    if (law == 0U) {{
        V = {p}_in_step(&s->inner, y_measured, r);
        *rejected = s->inner.last_rejected;
{fixed_step}    }} else if (law == 2U) {{
        V = s->v_int;
        s->v_int = {p}_low_gain_step(V, {P}_DT, {P}_KI, r, s->last_y, {P}_LG_LIMIT);
    }} else {{
        V = {zero};
    }}
    return V;
}}

real {p}_step({p}_state *s, real y_measured, real r)
{{
    real ym;
    real V = {zero};
    real Va;
    if ((isfinite(r) == 0) || ({fabs}(r) > {P}_R_MAX)) {{
        s->bad_reference = true;
        return s->last_V;
    }}
    s->bad_reference = false;
    ym = {p}_model_step({P}_B, {P}_A, s->zi, {P}_NZ, r);
    bool done = false;
    /* each law at most once a sample: a law that fails hands the sample on only with no finite
       command of its own (Supervisor.step) */
    for (int it = 0; (it <= {P}_N_LAWS) && !done; ++it) {{
        uint8_t stage = s->status;
        bool rejected;
        bool measured;
        int code;
        V = {p}_law_step(s, y_measured, r, &rejected);
        /* a sample the running law's outlier gate rejected is no measurement here either */
        measured = (isfinite(y_measured) != 0) && !rejected;
        if (measured) {{
            s->last_y = y_measured;
            s->e = y_measured - ym;
        }}
        if (isfinite(V) == 0) {{
            code = 1;
        }} else {{
            code = {p}_observe({P}_DC[stage], s->ds, s->sq, s->sg, measured ? s->e : NAN, r, V);
        }}
        if (code == 0) {{
            done = true;
        }} else {{
            {p}_fail(s, code);
            /* a finite command stands for this sample; the next law from the next */
            done = (s->status == stage) || (isfinite(V) != 0);
        }}
    }}
    if (isfinite(V) == 0) {{
        V = {zero};
    }}
    Va = {p}_min({p}_max(V, -{P}_V_LIMIT), {P}_V_LIMIT);
    s->saturated = (Va != V);
    if (s->saturated && !s->limit_said) {{
        s->limit_said = true;
        {p}_event_add(s, 4U);
    }}
    s->k += 1;
    s->last_V = Va;
    return Va;
}}
"""


def _generate_supervisor(desc: dict, name: str, single: bool) -> tuple[str, str]:
    gens = {"str": _generate_str, "physical": _generate_physical}
    inner = desc["inner"]
    ih, ic = gens[inner["kind"]](inner, f"{name}_in", single)
    fixed = desc.get("fixed")
    if fixed is not None:
        fh, fc = _generate_str(fixed, f"{name}_fx", single)
    tr = Translator(name, single)
    kernels = [tr.add(spec) for spec in _supervisor_kernels()]
    P = name.upper()
    laws = ["inner"] + list(desc["laws"])
    labels = {"inner": f"the supervised regulator ({desc['settings']['controller']}, {name}_in)",
              "fixed": f"fallback: fixed (the frozen DigitalSTR, {name}_fx)",
              "low_gain": "fallback: low_gain (the integral law)", "zero": "fallback: zero (0 V)"}
    status_doc = "\n".join(f"     {i} {labels[law]}" for i, law in enumerate(laws))
    dc = desc["dc"]
    n_rms = int(dc[0][sk.DC_N_RMS])
    nz = len(desc["b"]) - 1
    banner = _comment_block(desc, f"{name}: the supervised regulator of polyctl (Supervisor "
                                  f"around {'DigitalSTR' if inner['kind'] == 'str' else 'DigitalPhysical'}"
                                  f"), {'single' if single else 'double'} precision")
    inner_h = _header_body(ih, f"{name}_in")
    if fixed is not None:
        inner_h += "\n\n" + _header_body(fh, f"{name}_fx")
    header = _SUP_HEADER.format(
        banner=banner, guard=f"{P}_H", name=name, NAME=P, ctype="float" if single else "double",
        inner=inner_h, fixed_note=f" and {name}_fx" if fixed is not None else "",
        status_doc=status_doc, n_laws=len(desc["laws"]), n_events=8, n_rms=n_rms,
        fixed_field=(f"    {name}_fx_state fixed;  /* the fixed fallback law */\n"
                     if fixed is not None else ""),
        nzi=max(nz, 1), ds_size=sk.DS_SIZE, dt=tr.lit(desc["dt"]), v_limit=tr.lit(desc["v_limit"]),
        lg_limit=tr.lit(desc.get("lg_limit", desc["v_limit"])))
    dc_rows = []
    dc_names = ("v_limit", "error_limit", "n_hold", "n_sat", "n_rms", "n_grace", "gain_sign",
                "rms_limit", "y_scale")
    for i, row in enumerate(dc):
        vals = ", ".join(f"{tr.lit(v)} /* {n} */" for v, n in zip(row, dc_names))
        dc_rows.append(f"    {{{vals}}}, /* status {i} */")
    consts = "\n\n".join([
        "/* The detector's constants for each law (polyctl.regulator.supervisor_kernels DC_*) */",
        f"static const real {P}_DC[{len(dc)}][{sk.DC_SIZE}] = {{\n" + "\n".join(dc_rows) + "\n};",
        "/* The reference model's FOH filter G_m (zero-padded to its order + 1) */",
        _array(tr, f"{P}_B", desc["b"]),
        _array(tr, f"{P}_A", desc["a"]),
        f"#define {P}_NZ {nz} /* order of the filter */",
        "/* The law of each status: 0 the supervised one, 1 fixed, 2 low_gain, 3 zero */",
        f"static const uint8_t {P}_LAWS[{len(laws)}] = {{"
        + ", ".join(f"{_LAW_CODES[law]}U" for law in laws) + "};",
        "/* The event kind of each code of the detector (supervisor_kernels: 1 + the kind) */",
        f"static const uint8_t {P}_KIND[5] = {{0U, 0U, 1U, 2U, 3U}};",
        f"static const real {P}_KI = {tr.lit(desc['ki'])}; /* [V/(m s)] the low-gain law's gain */",
        f"static const real {P}_R_MAX = {tr.lit(desc['r_max'])}; /* [m] range of r */",
    ])
    fixed_step = (f"    }} else if (law == 1U) {{\n        V = {name}_fx_step(&s->fixed, y_measured, r);\n"
                  f"        *rejected = s->fixed.last_rejected;\n" if fixed is not None else "")
    wrapper = _SUP_WRAPPER.format(
        p=name, P=P, zero=tr.lit(0.0), fabs=tr.fn("fabs"), ds_r_scale=sk.DS_R_SCALE,
        dc_y_scale=sk.DC_Y_SCALE, fixed_step=fixed_step,
        fixed_reset=f"    {name}_fx_reset(&s->fixed);\n" if fixed is not None else "",
        fixed_init=f"    {name}_fx_init(&s->fixed);\n" if fixed is not None else "")
    parts = [banner, "", f'#include "{name}.h"', "", "#include <math.h>", "#include <stdbool.h>",
             "#include <stdint.h>", "#include <string.h>", "", f"typedef {name}_real real;", "",
             f"/* ---- the supervised regulator ({name}_in) ---- */", "",
             _source_body(ic, f"{name}_in"), ""]
    if fixed is not None:
        parts += [f"/* ---- the fixed fallback law ({name}_fx) ---- */", "",
                  _source_body(fc, f"{name}_fx"), ""]
    parts += ["/* ---- the supervisor ---- */", "", consts, "", tr.helpers(), "",
              "\n\n".join(kernels), "", wrapper]
    return header, "\n".join(parts)
