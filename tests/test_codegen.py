"""The generated C of the digital regulators against the Python ones, sample by sample.

The C is compiled with the strict warnings (as errors) of ``polyctl.codegen.build.STRICT_FLAGS``,
loaded through ctypes and stepped beside the Python regulator in closed loop with the plant
(``pc.simulate(..., engine="digital")``, the Python output driving the plant so that both see
the same measurements), with random dropouts (NaN) and outliers injected on the way in.

Tolerance of the double-precision comparison: the C runs the same operations in the same order
as the scalar kernels the Python regulator runs (translated from their source), so the two agree
to the rounding of the few library functions that may differ (``expm1``, and the smallest
eigenvalue of the excitation monitor: Jacobi rotations here, LAPACK there); the issue's bound is
``|V_c - V_py| <= 1e-12 max|V_py|`` at every sample, the maximum over the run being the voltage's
scale (a relative measure at each sample would be undefined where V crosses zero).
"""

import ctypes
import functools
import importlib.util
import itertools
import math
import os
import pathlib
import re
import shutil
import subprocess

import control as ct
import numpy as np
import pytest

import polyctl as pc
from polyctl import codegen
from polyctl.cli import main as cli_main
from polyctl.codegen import build
from polyctl.regulator import physical as ph

P = pc.ActuatorParams.paper()
ST = pc.STRSettings.default(P)
REL = 1e-12  # the bound, relative to the run's voltage scale (see the module docstring)


def _need(tool: str) -> str:
    path = shutil.which(tool)
    if path is None:
        if os.environ.get("CI"):
            raise AssertionError(f"{tool} is not installed; .ci/run installs it")
        pytest.skip(f"{tool} is not installed")
    return path


@pytest.fixture(scope="module", autouse=True)
def _compiler():
    if build.compiler() is None:
        if os.environ.get("CI"):
            raise AssertionError("no C compiler (cc/gcc) on the PATH")
        pytest.skip("no C compiler")


class Pair:
    """Steps the Python and the C regulator on the same samples; the Python one drives the plant.

    ``p_drop`` of the samples become NaN (dropouts), ``p_out`` get an outlier of ``out_size`` [m];
    ``freeze_at`` (a sample range) freezes both estimators there (``enabled = False``)."""

    def __init__(self, py, c, seed=0, p_drop=0.0, p_out=0.0, out_size=1e-3, freeze=None):
        self.py, self.c, self.dt = py, c, py.dt
        self.rng = np.random.default_rng(seed)
        self.p_drop, self.p_out, self.out_size = p_drop, p_out, out_size
        self.freeze = freeze
        self.Vp, self.Vc = [], []

    def reset(self):
        self.py.reset()
        self.c.reset()

    def step(self, y, r):
        k = len(self.Vp)
        u = self.rng.random()
        if u < self.p_drop:
            y = math.nan
        elif u < self.p_drop + self.p_out:
            y = y + self.out_size * self.rng.choice((-1.0, 1.0))
        if self.freeze is not None:
            on = not (self.freeze[0] <= k < self.freeze[1])
            self.py.enabled = on
            self.c.set_enabled(on)
        a = self.py.step(y, r)
        b = self.c.step(y, r)
        self.Vp.append(a)
        self.Vc.append(b)
        return a


class CSTR(build.CRegulator):
    """With the enabled flag of the state struct writable (the field after the counters)."""

    def set_enabled(self, on: bool) -> None:
        # layout of NAME_state: 51 reals, 3 x 32-bit integers, then started, enabled, ...
        off = 51 * ctypes.sizeof(self.real) + 12 + 1
        self._state[off] = 1 if on else 0


def physical(kw, dt=1e-3):
    """A DigitalPhysical from PHYS_BRANCHES' entry: settings fields, and ``gate`` for its
    ``outlier_gate``."""
    kw = dict(kw)
    gate = kw.pop("gate", 5.0)
    st = ph.PhysicalSettings.from_params(P, **kw)
    return pc.regulator.DigitalPhysical(P, dt=dt, settings=st, outlier_gate=gate)


def run_pair(kw, t_end=2.0, seed=1, p_drop=0.02, p_out=0.01, out_size=1e-3, freeze=None,
             dt=1e-3, scenario=None, flags=("-O2",), kind="str"):
    if kind == "str":
        d = pc.DigitalSTR(P, dt=dt, **kw)
        c = CSTR(d, flags=flags)
    else:
        d = physical(kw, dt)
        c = build.CRegulator(d, name="polyctl_phys", flags=flags)
    pair = Pair(d, c, seed, p_drop, p_out, out_size, freeze)
    sc = scenario or pc.scenarios.paper(t_end=t_end, change_at=t_end / 2)
    pc.simulate(sc, controller=pair, engine="digital")
    return d, np.array(pair.Vp), np.array(pair.Vc)


def assert_equal_runs(Vp, Vc):
    assert Vp.shape == Vc.shape and len(Vp) > 100
    assert np.all(np.isfinite(Vc))
    scale = np.max(np.abs(Vp))
    assert scale > 0.01  # the loop did something
    dv = np.abs(Vc - Vp)
    k = int(np.argmax(dv))
    assert dv[k] <= REL * scale, f"sample {k}: C {Vc[k]!r} against Python {Vp[k]!r}"


#: One configuration per branch of the settings the C must follow.
BRANCHES = {
    "default": {},
    "kalman": dict(settings=ST.replace(estimator="kalman")),
    "gradient": dict(settings=ST.replace(estimator="gradient")),
    "exponential": dict(settings=ST.replace(forgetting="exponential")),
    "directional": dict(settings=ST.replace(forgetting="directional")),
    "no_normalize": dict(settings=ST.replace(normalize=False)),
    "dead_zone": dict(dead_zone=2e-7),
    "excitation_floor": dict(settings=ST.replace(excitation_floor=0.05)),
    "leakage": dict(settings=ST.replace(leakage=0.05)),
    "covariance_reset": dict(settings=ST.replace(reset_threshold=3e-7, reset_time=0.02)),
    "no_gate": dict(settings=ST.replace(outlier_gate=0.0)),
    "no_lowpass": dict(settings=ST.replace(lowpass_cutoff=math.inf)),
    "v_limit_clamp": dict(v_limit=0.15),
    "v_limit_applied": dict(v_limit=0.15, anti_windup="applied"),
    "fixed": dict(adapt=False),
    "dropout_hold": dict(dropout="hold"),
}


@functools.lru_cache(maxsize=1)
def _default_run():
    return run_pair({})[1]


@pytest.mark.parametrize("branch", sorted(BRANCHES))
def test_c_follows_python_on_every_branch(branch):
    kw = BRANCHES[branch]
    d, Vp, Vc = run_pair(kw)
    assert_equal_runs(Vp, Vc)
    assert d.dropouts > 0  # the fault sequence reached the regulator
    if branch != "default":  # the branch changes what the regulator does
        V0 = _default_run()
        assert np.max(np.abs(Vp - V0)) > 1e-6


#: The settings branches of the physical controller (as tests/test_physical_compiled.py), and
#: the gate off.
PHYS_BRANCHES = {
    "default": {},
    "no_lowpass_no_rate_limit": dict(lowpass_cutoff=math.inf, rate_limit=math.inf),
    "saturated_dead_zone": dict(v_limit=0.05, dead_zone=1e-3),
    "frozen": dict(adapt=False),
    "kappa_estimated_5_modes": dict(estimate_kappa=True, n_modes=5),
    "1_mode": dict(n_modes=1),
    "60_modes_fast_forgetting": dict(n_modes=60, forgetting=2.0),
    "no_gate": dict(gate=0.0),
    # the regressor's voltage through a 5 Hz mode, a 30 ms sensor and 20 ms of delay (Pade)
    "known_dynamics": dict(known_dynamics=ct.tf([987.0], [1.0, 3.14, 987.0]) * ct.tf([1.0], [0.03, 1.0]),
                           known_delay=0.02),
}


@functools.lru_cache(maxsize=1)
def _default_physical_run():
    return run_pair({}, kind="physical")[1]


@pytest.mark.parametrize("branch", sorted(PHYS_BRANCHES))
def test_physical_c_follows_python_on_every_branch(branch):
    d, Vp, Vc = run_pair(PHYS_BRANCHES[branch], kind="physical")
    assert_equal_runs(Vp, Vc)
    assert d.dropouts > 0
    if branch != "no_gate":
        assert d.rejected > 0  # the 1 mm outliers are rejected by the gate
    if branch != "default":
        assert np.max(np.abs(Vp - _default_physical_run())) > 1e-6


def test_physical_single_precision_closed_loop_tracks_as_double():
    d = physical(dict(v_limit=0.3))
    sc = pc.scenarios.paper(t_end=8.0, change_at=4.0)
    res = {prec: pc.simulate(sc, controller=build.CRegulator(d, prec, name="ph"),
                             engine="digital") for prec in ("double", "single")}
    r = res["double"].signal("r")
    amp = np.max(np.abs(r))
    rms = {k: float(np.sqrt(np.mean((v.signal("y") - r) ** 2))) for k, v in res.items()}
    assert np.all(np.isfinite(res["single"].signal("V")))
    assert abs(rms["single"] - rms["double"]) <= 1e-3 * amp  # the bound


def test_frozen_estimator_and_outliers_beyond_the_range():
    # enabled = False over a stretch; outliers of 1 m are beyond Y_MAX_SCALED output scales
    d, Vp, Vc = run_pair({}, freeze=(1000, 2500), p_out=0.005, out_size=1.0)
    assert_equal_runs(Vp, Vc)
    assert d.rejected > 0


def test_single_precision_closed_loop_tracks_as_double():
    # the bound: RMS tracking error within 0.1% of the reference amplitude of double's
    d = pc.DigitalSTR(P, dt=1e-3, v_limit=0.2)
    sc = pc.scenarios.paper(t_end=8.0, change_at=4.0)
    res = {prec: pc.simulate(sc, controller=build.CRegulator(d, prec), engine="digital")
           for prec in ("double", "single")}
    r = res["double"].signal("r")
    amp = np.max(np.abs(r))
    rms = {k: float(np.sqrt(np.mean((v.signal("y") - r) ** 2))) for k, v in res.items()}
    assert np.all(np.isfinite(res["single"].signal("V")))
    assert abs(rms["single"] - rms["double"]) <= 1e-3 * amp


def test_header_api_and_sizes(tmp_path):
    d = pc.DigitalSTR(P, dt=1e-3)
    for prec in ("double", "single"):
        h, c = codegen.export_c(d, tmp_path, name=f"str_{prec}", precision=prec)
        text = h.read_text()
        real = f"str_{prec}_real"
        assert f"void str_{prec}_init(str_{prec}_state *s);" in text
        assert f"void str_{prec}_reset(str_{prec}_state *s);" in text
        assert f"{real} str_{prec}_step(str_{prec}_state *s, {real} y_measured, {real} r);" in text
        src = c.read_text()
        includes = {line.split()[1] for line in src.splitlines() if line.startswith("#include")}
        assert includes == {f'"str_{prec}.h"', "<math.h>", "<stdbool.h>", "<stdint.h>",
                            "<string.h>"}
        for banned in ("malloc", "calloc", "realloc", "free(", "printf"):
            assert banned not in src
        # no global mutable state: every object at file scope is a const table
        file_scope = re.findall(r"^static\s+(?!const\b)[\w ]+?\b\w+\s*(?:\[[^\]]*\])*\s*[=;]", src,
                                flags=re.M)
        assert not file_scope, file_scope
        # no recursion: a function calls only those defined above it (C needs no prototypes)
        defs = list(re.finditer(r"^(?:static )?\w+ (\w+)\([^)]*\)\s*\{", src, flags=re.M))
        names = [m.group(1) for m in defs]
        assert f"str_{prec}_step" in names and len(names) > 10
        for k, m in enumerate(defs):
            body = src[m.end():defs[k + 1].start() if k + 1 < len(defs) else len(src)]
            called = set(re.findall(rf"\b(str_{prec}_\w+)\(", body))
            assert not called & set(names[k:]), (names[k], called & set(names[k:]))
        if prec == "single":  # every literal suffixed: none is a double in float code
            body = src.split("typedef str_single_real real;")[1]
            body = re.sub(r"/\*.*?\*/", "", body, flags=re.S)
            bare = re.findall(r"(?<![\w.])\d+\.\d*(?:e[-+]?\d+)?(?![\w.f])", body)
            assert not bare, bare[:5]
        lib = build.CRegulator(d, prec, name=f"str_{prec}", workdir=tmp_path / prec)
        # the state of the STR is at most 1 KiB in single precision (the target)
        assert lib.state_bytes <= (1024 if prec == "single" else 2048)


def test_bad_arguments_are_refused(tmp_path):
    d = pc.DigitalSTR(P, dt=1e-3)
    with pytest.raises(ValueError, match="precision"):
        codegen.export_c(d, tmp_path, precision="half")
    with pytest.raises(ValueError, match="name"):
        codegen.export_c(d, tmp_path, name="1bad")
    with pytest.raises(TypeError, match="regulator"):
        codegen.export_c(object(), tmp_path)


def test_reset_and_bad_reference():
    d = pc.DigitalSTR(P, dt=1e-3)
    c = build.CRegulator(d)
    first = [c.step(0.0, 1e-4) for _ in range(50)]
    c.reset()
    again = [c.step(0.0, 1e-4) for _ in range(50)]
    assert first == again and first[-1] != 0.0
    # a non-finite or out-of-range reference changes nothing: the last voltage again
    assert c.step(0.0, math.nan) == again[-1]
    assert c.step(0.0, 1e3) == again[-1]  # 1 km: beyond Y_MAX_SCALED output scales
    fresh = build.CRegulator(d)
    ref = [fresh.step(0.0, 1e-4) for _ in range(51)]
    assert c.step(0.0, 1e-4) == ref[-1]


def test_settings_json_round_trip(tmp_path):
    d = pc.DigitalSTR(P, dt=1e-3, v_limit=0.3)
    path = codegen.save_settings(d, tmp_path / "str.json")
    desc = codegen.load_settings(path)
    L = pc.compiled.DIGITAL_CONSTANTS
    assert desc["c"][L["v_limit"]] == [0.3] and desc["c"][L["v_clamp"]] == [0.3]
    h1 = codegen.generate(codegen.describe(d))
    assert codegen.generate(desc) == h1
    with pytest.raises(ValueError, match="format"):
        (tmp_path / "bad.json").write_text('{"format": "other"}')
        codegen.load_settings(tmp_path / "bad.json")


@pytest.mark.slow
def test_c_follows_python_for_1e5_samples_with_faults():
    # the paper scenario (60 s at 1 ms; 30 s for the physical controller), every branch with
    # heavier faults and the ageing case with noise: 2.4 10^5 samples
    n = 0
    _, Vp, Vc = run_pair({}, scenario=pc.scenarios.paper(t_end=60.0), p_drop=0.05, p_out=0.02)
    assert_equal_runs(Vp, Vc)
    n += len(Vp)
    for seed, kw in enumerate(BRANCHES.values()):
        _, Vp, Vc = run_pair(kw, t_end=3.0, seed=seed + 10, p_drop=0.1, p_out=0.05)
        assert_equal_runs(Vp, Vc)
        n += len(Vp)
    _, Vp, Vc = run_pair({}, scenario=pc.scenarios.paper(t_end=30.0), p_drop=0.05, p_out=0.02,
                         kind="physical")
    assert_equal_runs(Vp, Vc)
    n += len(Vp)
    for seed, kw in enumerate(PHYS_BRANCHES.values()):
        _, Vp, Vc = run_pair(kw, t_end=3.0, seed=seed + 40, p_drop=0.1, p_out=0.05,
                             kind="physical")
        assert_equal_runs(Vp, Vc)
        n += len(Vp)
    # a robustness case: the capacitance ageing 15% over three cycles, with measurement noise
    sc = pc.scenarios.ageing(cycles=3.0, fast_cycles=1.0, noise_std=2e-7)
    for kind in ("str", "physical"):
        _, Vp, Vc = run_pair({}, scenario=sc, p_drop=0.02, p_out=0.01, kind=kind)
        assert_equal_runs(Vp, Vc)
        n += len(Vp)
    assert n >= 100_000


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["str", "physical"])
def test_single_precision_on_the_paper_case_and_ageing(kind):
    # 30 s of the paper case and the ageing case, saturating at 0.3 V: single within 1e-3 of
    # the reference amplitude of double in RMS tracking error (the bound), and finite
    reg = pc.DigitalSTR(P, dt=1e-3, v_limit=0.3) if kind == "str" else physical(dict(v_limit=0.3))
    for sc in (pc.scenarios.paper(t_end=30.0),
               pc.scenarios.ageing(cycles=3.0, fast_cycles=1.0, noise_std=2e-7)):
        res = {prec: pc.simulate(sc, controller=build.CRegulator(reg, prec, name="sp"),
                                 engine="digital") for prec in ("double", "single")}
        r = res["double"].signal("r")
        amp = np.max(np.abs(r))
        rms = {k: float(np.sqrt(np.mean((v.signal("y") - r) ** 2))) for k, v in res.items()}
        assert np.all(np.isfinite(res["single"].signal("V")))
        assert abs(rms["single"] - rms["double"]) <= 1e-3 * amp, rms


@pytest.mark.slow
def test_sanitizers():
    _need("gcc")
    flags = ("-O1", "-g", "-fsanitize=address,undefined", "-fno-sanitize-recover=all",
             "-fno-omit-frame-pointer")
    regs = {"str": lambda: pc.DigitalSTR(P, dt=1e-3, v_limit=0.2), "phys": lambda: physical({}),
            "sup": lambda: pc.regulator.Supervisor(pc.DigitalSTR(P, dt=1e-3, v_limit=0.2))}
    for kind, make in regs.items():
        d = make()
        for prec in ("double", "single"):
            h, c = codegen.export_c(d, build.tempfile.mkdtemp(), name="asan_str", precision=prec)
            main = c.parent / "main.c"
            main.write_text(_SANITIZER_MAIN.replace("double", "asan_str_real"))
            exe = c.parent / "asan"
            cmd = ["gcc", *build.STRICT_FLAGS, "-Wno-conversion", *flags, "-o", str(exe), str(c),
                   str(main), "-lm"]
            subprocess.run(cmd, check=True)
            out = subprocess.run([str(exe)], capture_output=True, text=True)
            assert out.returncode == 0, (kind, prec, out.stderr)
            assert "ok" in out.stdout


_SANITIZER_MAIN = r"""
#include <math.h>
#include <stdio.h>
#include "asan_str.h"
int main(void)
{
    asan_str_state s;
    double y = 0.0, v = 0.0;
    unsigned long lcg = 12345UL;
    asan_str_init(&s);
    for (int k = 0; k < 200000; ++k) {
        double r = (k / 20000) % 2 ? 1e-4 : -5e-5;
        double ym = y;
        lcg = lcg * 1103515245UL + 12345UL;
        if ((lcg >> 16) % 50 == 0) ym = NAN;
        else if ((lcg >> 16) % 70 == 0) ym = y + 1e-3;
        else if ((lcg >> 16) % 500 == 0) ym = INFINITY;
        v = asan_str_step(&s, ym, r);
        if (!isfinite(v)) { printf("non-finite\n"); return 1; }
        y += 1e-3 * (2.0e-4 * v - 3.0 * y);   /* a crude first-order plant */
        if (k == 100000) asan_str_reset(&s);
        if (k == 150000) (void)asan_str_step(&s, 0.0, NAN);   /* a bad reference */
    }
    printf("ok %g\n", v);
    return 0;
}
"""


@pytest.mark.parametrize("kind", ["str", "physical"])
def test_cppcheck_finds_nothing(tmp_path, kind):
    cppcheck = _need("cppcheck")
    d = pc.DigitalSTR(P, dt=1e-3, v_limit=0.2) if kind == "str" else physical({})
    for prec in ("double", "single"):
        h, c = codegen.export_c(d, tmp_path, name=f"chk_{prec}", precision=prec)
        out = subprocess.run([cppcheck, "--enable=warning,performance,portability",
                              "--std=c99", "--error-exitcode=1", "--quiet", str(c)],
                             capture_output=True, text=True)
        assert out.returncode == 0, out.stderr


#: MISRA C 2012 rules the generated code is known to depart from, all advisory or of style (the
#: README says why): 2.5 an unused macro (the sample time, for the caller), 8.7 external linkage
#: of a function only this unit uses (the API), 8.9 the constant tables at file scope, 12.1
#: implicit precedence (cppcheck 2.10 reports it on every conditional expression with
#: arithmetic in a branch, parenthesised or not), 15.5 early returns (as the Python).
MISRA_KNOWN = {"2.5", "8.7", "8.9", "12.1", "15.5"}


@pytest.mark.slow
def test_misra_findings_are_the_known_ones(tmp_path):
    cppcheck = _need("cppcheck")
    found = set()
    regs = {"str": pc.DigitalSTR(P, dt=1e-3, v_limit=0.2, settings=ST.replace(
        excitation_floor=0.05, reset_threshold=1e-6)), "phys": physical({}),
        "sup_str": pc.regulator.Supervisor(pc.DigitalSTR(P, dt=1e-3)),
        "sup_phys": pc.regulator.Supervisor(physical({}))}
    for (kind, d), prec in itertools.product(regs.items(), ("double", "single")):
        h, c = codegen.export_c(d, tmp_path, name=f"m_{kind}_{prec}", precision=prec)
        out = subprocess.run([cppcheck, "--addon=misra", "--std=c99", "--quiet", str(c)],
                             capture_output=True, text=True)
        found |= set(re.findall(r"misra-c2012-(\d+\.\d+)", out.stderr))
    # the add-on ran: the early returns (15.5) are always there
    assert "15.5" in found, f"cppcheck's MISRA add-on did not run: {out.stderr[:500]}"
    assert found <= MISRA_KNOWN, sorted(found - MISRA_KNOWN)


def test_notebook_to_c_in_three_commands(tmp_path):
    # the README's path: save the settings in the notebook, polyctl export-c, cc
    d = pc.DigitalSTR(P, dt=1e-3, v_limit=0.3, dead_zone=1e-8)
    codegen.save_settings(d, tmp_path / "settings.json")
    assert cli_main(["export-c", str(tmp_path / "settings.json"), "--out", str(tmp_path / "c"),
                     "--precision", "single", "--quiet"]) == 0
    obj = tmp_path / "c" / "polyctl_str.o"
    subprocess.run([build.compiler(), *build.STRICT_FLAGS, "-O2", "-c",
                    str(tmp_path / "c" / "polyctl_str.c"), "-o", str(obj)], check=True)
    assert obj.stat().st_size > 0
    # the same code as export_c from the object itself
    ref_h, ref_c = codegen.export_c(d, tmp_path / "ref", precision="single")
    assert ref_c.read_text() == (tmp_path / "c" / "polyctl_str.c").read_text()


def test_export_c_cli_refuses_bad_settings(tmp_path, capsys):
    (tmp_path / "x.json").write_text("{}")
    with pytest.raises(SystemExit) as exc:
        cli_main(["export-c", str(tmp_path / "x.json"), "--out", str(tmp_path)])
    assert exc.value.code == 2
    assert "format" in capsys.readouterr().err


def test_desktop_example_runs_the_generated_code_against_the_plant(tmp_path):
    here = pathlib.Path(__file__).resolve().parents[1] / "examples" / "embedded"
    spec = importlib.util.spec_from_file_location("generate", here / "generate.py")
    gen = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(gen)
    gen.main(tmp_path)
    exe = tmp_path / "loop"
    subprocess.run([build.compiler(), *build.STRICT_FLAGS, "-O2", "-I", str(tmp_path), "-o",
                    str(exe), str(here / "desktop_loop.c"), str(tmp_path / "polyctl_str.c"),
                    "-lm"], check=True)
    out = subprocess.run([str(exe)], capture_output=True, text=True, check=True)
    rms_percent = float(re.search(r"\(([\d.]+)% of the step\)", out.stderr).group(1))
    # 5 s after the step the reference model itself is within (1 + 7.5) e^-7.5 = 0.5% of it;
    # the adapted loop tracks it to a few percent (1.4% measured): 5% fails a loop gone wrong
    assert rms_percent < 5.0, out.stderr
    assert out.stdout.startswith("t,r,y,V") and len(out.stdout.splitlines()) > 3000


# -- the supervised regulator ----------------------------------------------------------------------
class SupervisedPair(Pair):
    """A Pair of the Python Supervisor and its generated C, with the status of both at each
    sample."""

    def __init__(self, py, c, **kw):
        super().__init__(py, c, **kw)
        self.status_py, self.status_c = [], []

    def step(self, y, r):
        V = super().step(y, r)
        self.status_py.append(self.py._stage)
        self.status_c.append(self.c.status())
        return V


def _bender(t_end=30.0):
    # a second bending mode at 2 Hz that the models do not know: the physical controller's loop
    # swings between the limits and the supervisor falls back (about 3.2 s at dt = 0.01 s)
    return pc.scenarios.paper(t_end=t_end).replace(mechanics=pc.sim.studies.bender_mode(2.0))


#: Supervised configurations: (the Supervisor, the scenario, the events' kinds expected).
SUPERVISED = {
    # healthy: the paper case at 1 ms, nothing declared, no command beyond 1 V
    "str_paper_healthy": (lambda: pc.regulator.Supervisor(pc.DigitalSTR(P, dt=1e-3)),
                          lambda: pc.scenarios.paper(t_end=4.0, change_at=2.0), []),
    "physical_paper_healthy": (lambda: pc.regulator.Supervisor(physical({}, dt=1e-3)),
                               lambda: pc.scenarios.paper(t_end=2.0, change_at=1.0), []),
    # a limit cycle, then the fixed law (the frozen DigitalSTR generated beside)
    "physical_bender_fixed": (
        lambda: pc.regulator.Supervisor(pc.regulator.DigitalPhysical(P, dt=0.01)), _bender,
        ["limit", "limit_cycle", "fallback"]),
    # the same into the low-gain integral law
    "physical_bender_low_gain": (
        lambda: pc.regulator.Supervisor(pc.regulator.DigitalPhysical(P, dt=0.01),
                                        fallback=("low_gain", "zero")), _bender,
        ["limit", "limit_cycle", "fallback"]),
    # windup at a 50 mV limit, the fixed law, its divergence, the low-gain law: status 2
    "str_windup_chain": (
        lambda: pc.regulator.Supervisor(pc.DigitalSTR(P, dt=0.01, v_limit=0.05)), _bender,
        ["saturation", "fallback", "divergence", "fallback"]),
}


@functools.cache
def _supervised_run(case, p_drop, p_out):
    make, scenario, _ = SUPERVISED[case]
    sup = make()
    c = build.CRegulator(sup, name="sup")
    pair = SupervisedPair(sup, c, seed=3, p_drop=p_drop, p_out=p_out)
    # the pair is the supervisor: the engine's own would clamp and judge it a second time
    pc.simulate(scenario(), controller=pair, engine="digital", supervisor=False)
    return sup, c, pair


@pytest.mark.parametrize("faults", [(0.0, 0.0), (0.02, 0.01)], ids=["clean", "faults"])
@pytest.mark.parametrize("case", sorted(SUPERVISED))
def test_supervised_c_follows_python(case, faults):
    # the non_finite condition stays Python-only: no generated law can return a non-finite
    # voltage (a non-finite update keeps the last state and gives 0 V), and no setting makes one
    sup, c, pair = _supervised_run(case, *faults)
    assert_equal_runs(np.array(pair.Vp), np.array(pair.Vc))
    assert pair.status_c == pair.status_py  # the same law at every sample
    py_events = [(round(t / sup.dt), kind) for t, kind, _ in sup.events]
    assert c.events() == py_events
    kinds = [kind for _, kind in py_events]
    expected = SUPERVISED[case][2]
    if faults[0] == 0:
        assert kinds == expected
    else:  # the faults may change which condition holds first, not how far the chain goes
        assert kinds.count("fallback") == expected.count("fallback")
    if faults[0] > 0:
        assert sup.controller.dropouts > 0  # the fault sequence reached the regulator


def test_supervised_falls_back_near_3_2_s():
    # the case of the supervisor's own tests: the physical controller at dt = 0.01 s on the
    # bender, a limit cycle declared about 3.2 s in, the fixed law from there
    sup, c, pair = _supervised_run("physical_bender_fixed", 0.0, 0.0)
    (k_cycle, kind), = [e for e in c.events() if e[1] == "limit_cycle"]
    assert 3.0 <= k_cycle * sup.dt <= 3.4
    assert c.status() == 1 and pair.status_c[k_cycle + 1] == 1


def test_supervised_reset_clears_status_and_events():
    sup, c, pair = _supervised_run("str_windup_chain", 0.0, 0.0)
    c2 = build.CRegulator(SUPERVISED["str_windup_chain"][0](), name="sup")
    ys = [0.0] * 20
    first = [c2.step(y, 1e-4) for y in ys]
    c2.reset()
    assert c2.status() == 0 and c2.events() == []
    assert [c2.step(y, 1e-4) for y in ys] == first
    # a non-finite reference changes nothing
    k = len(c2.events())
    assert c2.step(0.0, math.nan) == first[-1] and len(c2.events()) == k


@pytest.mark.parametrize("case", ["str_paper_healthy", "physical_bender_fixed"])
def test_supervised_single_precision_tracks_as_double(case):
    # the bound: RMS tracking error of single within 0.1% of the reference amplitude of
    # double's (the fallback may be declared a sample apart: both then run the same fixed law)
    make, scenario, _ = SUPERVISED[case]
    sc = scenario()
    res = {prec: pc.simulate(sc, controller=build.CRegulator(make(), prec, name="sp"),
                             engine="digital", supervisor=False) for prec in ("double", "single")}
    r = res["double"].signal("r")
    amp = np.max(np.abs(r))
    rms = {k: float(np.sqrt(np.mean((v.signal("y") - r) ** 2))) for k, v in res.items()}
    assert np.all(np.isfinite(res["single"].signal("V")))
    assert np.max(np.abs(res["single"].signal("V"))) <= 1.0  # the supervisor's limit
    assert abs(rms["single"] - rms["double"]) <= 1e-3 * amp, rms


def test_supervised_header_and_source(tmp_path):
    sup = SUPERVISED["physical_bender_fixed"][0]()
    for prec in ("double", "single"):
        name = f"sv_{prec}"
        h, c = codegen.export_c(sup, tmp_path, name=name, precision=prec)
        text, src = h.read_text(), c.read_text()
        real = f"{name}_real"
        for decl in (f"void {name}_init({name}_state *s);", f"void {name}_reset({name}_state *s);",
                     f"{real} {name}_step({name}_state *s, {real} y_measured, {real} r);",
                     f"uint8_t {name}_status(const {name}_state *s);"):
            assert decl in text
        # the codes are documented: every law of the chain, every event kind
        assert "1 fallback: fixed" in text and "2 fallback: low_gain" in text
        for k, kind in enumerate(pc.regulator.supervisor.EVENT_KINDS):
            assert f"{k} {kind}" in text
        includes = {line.split()[1] for line in src.splitlines() if line.startswith("#include")}
        assert includes == {f'"{name}.h"', "<math.h>", "<stdbool.h>", "<stdint.h>", "<string.h>"}
        for banned in ("malloc", "calloc", "realloc", "free(", "printf"):
            assert banned not in src
        assert not re.findall(r"^static\s+(?!const\b)[\w ]+?\b\w+\s*(?:\[[^\]]*\])*\s*[=;]", src,
                              flags=re.M)
        defs = list(re.finditer(r"^(?:static )?\w+ (\w+)\([^)]*\)\s*\{", src, flags=re.M))
        names = [m.group(1) for m in defs]
        for k, m in enumerate(defs):
            body = src[m.end():defs[k + 1].start() if k + 1 < len(defs) else len(src)]
            called = set(re.findall(rf"\b({name}_\w+)\(", body))
            assert not called & set(names[k:]), (names[k], called & set(names[k:]))
        # the detector is translated from the scalar functions the Python supervisor runs
        assert "observe of polyctl.regulator.supervisor_kernels (translated)" in src
        lib = build.CRegulator(sup, prec, name=name, workdir=tmp_path / prec)
        assert lib.supervised and lib.status() == 0


@pytest.mark.parametrize("kind", ["str", "physical"])
def test_supervised_cppcheck_finds_nothing(tmp_path, kind):
    cppcheck = _need("cppcheck")
    inner = pc.DigitalSTR(P, dt=1e-3) if kind == "str" else physical({})
    for prec in ("double", "single"):
        h, c = codegen.export_c(pc.regulator.Supervisor(inner), tmp_path, name=f"chk_{prec}",
                                precision=prec)
        out = subprocess.run([cppcheck, "--enable=warning,performance,portability",
                              "--std=c99", "--error-exitcode=1", "--quiet", str(c)],
                             capture_output=True, text=True)
        assert out.returncode == 0, out.stderr


def test_supervised_settings_round_trip_and_refusals(tmp_path):
    sup = pc.regulator.Supervisor(pc.DigitalSTR(P, dt=1e-3), fallback=("low_gain", "zero"))
    path = codegen.save_settings(sup, tmp_path / "sup.json")
    desc = codegen.load_settings(path)
    assert desc["kind"] == "supervisor" and desc["fixed"] is None
    assert desc["dc"][2][1] == math.inf  # the low-gain law is not judged by divergence
    assert codegen.generate(desc) == codegen.generate(codegen.describe(sup))
    assert codegen.default_name(desc) == "polyctl_str"
    # polyctl export-c takes the supervisor's settings as those of a plain regulator
    assert cli_main(["export-c", str(path), "--out", str(tmp_path / "c"), "--quiet"]) == 0
    assert (tmp_path / "c" / "polyctl_str.c").read_text() == codegen.generate(desc)[1]
    with pytest.raises(TypeError, match="fallback"):
        codegen.describe(pc.regulator.Supervisor(pc.DigitalSTR(P, dt=1e-3),
                                                 fallback=pc.DigitalSTR(P, dt=1e-3)))
    with pytest.raises(TypeError, match="DigitalSTR or a DigitalPhysical"):
        codegen.describe(pc.regulator.Supervisor(build.CRegulator(pc.DigitalSTR(P, dt=1e-3)),
                                                 dc_gain=P.dc_gain))


@pytest.mark.slow
def test_supervised_c_follows_python_on_long_runs_with_heavy_faults():
    # 60 s of the paper case at 1 ms behind the supervisor, and the bender cases with 5%
    # dropouts and 2% outliers: the same voltage, status and events at every sample
    cases = [(lambda: pc.regulator.Supervisor(pc.DigitalSTR(P, dt=1e-3)),
              pc.scenarios.paper(t_end=60.0))]
    cases += [(make, scenario()) for make, scenario, _ in SUPERVISED.values()]
    n = 0
    for seed, (make, sc) in enumerate(cases):
        sup = make()
        c = build.CRegulator(sup, name="sup")
        pair = SupervisedPair(sup, c, seed=seed + 60, p_drop=0.05, p_out=0.02)
        pc.simulate(sc, controller=pair, engine="digital", supervisor=False)
        assert_equal_runs(np.array(pair.Vp), np.array(pair.Vc))
        assert pair.status_c == pair.status_py
        assert c.events() == [(round(t / sup.dt), kind) for t, kind, _ in sup.events][-8:]
        n += len(pair.Vp)
    assert n >= 70_000
