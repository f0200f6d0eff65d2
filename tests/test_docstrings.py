"""Every public name has a numpydoc docstring that matches its signature, and its examples run.

The public names are those in ``__all__`` of :mod:`polyctl` and of every module and subpackage of
the package. Each is checked in the module that defines it (a name re-exported by a package is
checked once): a docstring, a ``Parameters`` section listing exactly the signature's parameters
(``self``, ``cls``, ``*args`` and ``**kwargs`` aside; a dataclass's fields may be listed under
``Attributes`` instead), a ``Returns`` (or ``Yields``) section when the
function returns a value, and, for a class, the same for its public methods. Every function and
class has an ``Examples`` section (but those listed in :data:`EXAMPLES_PENDING`), and the
``Examples`` sections run as doctests.
"""

from __future__ import annotations

import ast
import dataclasses
import doctest
import importlib
import inspect
import pkgutil
import textwrap
import types
import warnings

import numpy as np
import pytest
from numpydoc.docscrape import NumpyDocString

import polyctl as pc

#: Modules whose public names are checked, each in the module that defines them.
MODULES = [
    "polyctl._validate",
    "polyctl.discretize",
    "polyctl.model.params",
    "polyctl.model.exact",
    "polyctl.model.symbolic",
    "polyctl.model.reduction",
    "polyctl.model.plant",
    "polyctl.model.analysis",
    "polyctl.model.large_signal",
    "polyctl.model.hysteresis",
    "polyctl.regulator.compensation",
    "polyctl.identify.checks",
    "polyctl.identify.design",
    "polyctl.identify.dynamics",
    "polyctl.identify.frequency",
    "polyctl.identify.hysteresis",
    "polyctl.identify.identifiability",
    "polyctl.identify.impedance",
    "polyctl.identify.lsq",
    "polyctl.identify.plot",
    "polyctl.identify.result",
    "polyctl.identify.step",
    "polyctl.sim.schedules",
    "polyctl.sim.references",
    "polyctl.sim.scenario",
    "polyctl.sim.metrics",
    "polyctl.sim.sweeps",
    "polyctl.sim.montecarlo",
    "polyctl.plotting",
    "polyctl.paper.figures",
    "polyctl.compiled",
    "polyctl.codegen",
    "polyctl.codegen.build",
    "polyctl.codegen.translate",
    "polyctl.regulator.settings",
    "polyctl.regulator.kernels",
    "polyctl.regulator.supervisor_kernels",
    "polyctl.regulator.estimators",
    "polyctl.regulator.oracle",
    "polyctl.regulator.blocks",
    "polyctl.regulator.digital",
    "polyctl.regulator.supervisor",
    "polyctl.sim.sampled",
    "polyctl.sim.results",
    "polyctl.sim.digital_loop",
    "polyctl.sim.engines",
    "polyctl.sim.loops",
    "polyctl.sim.simulation",
    "polyctl.sim.scenarios",
    "polyctl.sim.physical_loop",
    "polyctl.regulator.physical",
    "polyctl.regulator.physical_design",
    "polyctl.regulator.protocol",
    "polyctl.regulator.pole_placement",
    "polyctl.sim.plants",
    "polyctl.sim.controllers",
    "polyctl.sim.studies",
    "polyctl.sim.margins",
    "polyctl.cli",
]

#: Public functions and classes of MODULES still without an ``Examples`` section, each with why;
#: a name leaves the list when its example is written (test_the_pending_examples_are_current).
#: Constants and other plain data are not functions or classes and need none.
EXAMPLES_PENDING = {
}

#: Parameters that need no entry of their own.
_UNDOCUMENTED_PARAMETERS = {"self", "cls"}


def package_modules() -> list[types.ModuleType]:
    """Every module of the package, imported (the private ``_validate`` included)."""
    mods = [pc]
    for info in pkgutil.walk_packages(pc.__path__, prefix="polyctl."):
        mods.append(importlib.import_module(info.name))
    return mods


def public_objects() -> dict[str, list[tuple[str, object]]]:
    """``{defining module: [(qualified name, object)]}`` of the functions and classes named in any
    ``__all__`` of the package."""
    found: dict[str, dict[str, object]] = {}
    for mod in package_modules():
        for name in getattr(mod, "__all__", ()):
            obj = getattr(mod, name)
            if not (inspect.isfunction(obj) or inspect.isclass(obj)):
                continue
            home = getattr(obj, "__module__", "") or ""
            if not home.startswith("polyctl"):
                continue
            found.setdefault(home, {})[f"{home}.{obj.__qualname__}"] = obj
    return {mod: sorted(objs.items()) for mod, objs in found.items()}


def _documented_names(doc: NumpyDocString) -> list[str]:
    names = []
    for section in ("Parameters", "Other Parameters"):
        for param in doc[section]:
            for name in param.name.split(","):
                name = name.strip().lstrip("*")
                if name:
                    names.append(name)
    return names


def _signature_names(func, is_method: bool) -> list[str]:
    try:
        sig = inspect.signature(func)
    except (TypeError, ValueError):
        return []
    names = []
    for i, param in enumerate(sig.parameters.values()):
        if param.kind in (param.VAR_POSITIONAL, param.VAR_KEYWORD):
            continue
        if param.name in _UNDOCUMENTED_PARAMETERS or (is_method and i == 0):
            continue
        names.append(param.name)
    return names


def _returns_value(func) -> bool:
    """Whether ``func`` returns something: its return annotation, else a ``return <value>`` or a
    ``yield`` in its own body."""
    ann = inspect.signature(func).return_annotation
    if ann is not inspect.Signature.empty:
        return ann not in (None, "None")
    try:
        source = textwrap.dedent(inspect.getsource(func))
    except (OSError, TypeError):
        return False
    tree = ast.parse(source)
    top = tree.body[0]
    todo = list(ast.iter_child_nodes(top))
    while todo:
        node = todo.pop()
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda, ast.ClassDef)):
            continue
        if isinstance(node, (ast.Yield, ast.YieldFrom)):
            return True
        if isinstance(node, ast.Return) and node.value is not None and not (
                isinstance(node.value, ast.Constant) and node.value.value is None):
            return True
        todo.extend(ast.iter_child_nodes(node))
    return False


def _parse(obj) -> tuple[NumpyDocString | None, list[str]]:
    text = inspect.getdoc(obj) if not inspect.isclass(obj) else obj.__doc__
    if not text or not text.strip():
        return None, ["no docstring"]
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        doc = NumpyDocString(inspect.cleandoc(text))
    return doc, [f"numpydoc: {w.message}" for w in caught]


def _check_callable(func, doc: NumpyDocString, is_method: bool) -> list[str]:
    problems = []
    documented = _documented_names(doc)
    covered = list(documented)
    if inspect.isclass(func) and dataclasses.is_dataclass(func):  # a field is an attribute too
        covered += [a.name for a in doc["Attributes"]]
    expected = _signature_names(func, is_method)
    if expected and not covered:
        problems.append("no Parameters section")
    else:
        for name in expected:
            if name not in covered:
                problems.append(f"parameter {name!r} not documented")
    try:
        params = inspect.signature(func).parameters
    except (TypeError, ValueError):
        params = {}
    has_var = any(p.kind in (p.VAR_POSITIONAL, p.VAR_KEYWORD) for p in params.values())
    for name in documented:
        if name not in params and not has_var:
            problems.append(f"documented parameter {name!r} is not in the signature")
    if not inspect.isclass(func) and _returns_value(func) and not (doc["Returns"] or doc["Yields"]):
        problems.append("no Returns section")
    return problems


def _own_methods(cls) -> list[tuple[str, object]]:
    """Public methods and properties written in ``cls`` itself (not inherited, not generated by
    :mod:`dataclasses`)."""
    out = []
    for name, member in vars(cls).items():
        if name.startswith("_"):
            continue
        if isinstance(member, (staticmethod, classmethod)):
            member = member.__func__
        if isinstance(member, property) or inspect.isfunction(member):
            func = member.fget if isinstance(member, property) else member
            if func is None or getattr(func, "__module__", None) != cls.__module__:
                continue
            out.append((name, member))
    return out


def missing_sections(obj) -> list[str]:
    """What the docstring of a public function or class lacks, one entry per problem (empty when
    complete); a class's public methods and properties are checked too (a property may be
    documented in the class's ``Attributes`` section instead of its own docstring)."""
    doc, problems = _parse(obj)
    if doc is None:
        return problems
    if inspect.isclass(obj):
        init_target = obj
        if not dataclasses.is_dataclass(obj) and "__init__" not in vars(obj) and "__new__" not in vars(obj):
            init_target = None  # inherits its constructor: documented where it is defined
        if init_target is not None:
            problems += _check_callable(init_target, doc, is_method=False)
        for name, member in _own_methods(obj):
            if isinstance(member, property):
                attributes = {a.name for a in doc["Attributes"]}
                if not (member.__doc__ or "").strip() and name not in attributes:
                    problems.append(f"property {name}: no docstring and not in Attributes")
                continue
            raw = vars(obj)[name]
            is_method = not isinstance(raw, staticmethod)
            mdoc, mproblems = _parse(member)
            if mdoc is not None:
                mproblems += _check_callable(member, mdoc, is_method=is_method)
            problems += [f"{name}: {p}" for p in mproblems]
    else:
        problems += _check_callable(obj, doc, is_method=False)
    return problems


_OBJECTS = public_objects()


def test_every_defining_module_is_known():
    """A module defining public names is checked or listed as to be added in MODULES' comment."""
    source = inspect.getsource(inspect.getmodule(test_every_defining_module_is_known))
    unknown = [m for m in _OBJECTS if f'"{m}"' not in source]
    assert not unknown, f"modules defining public names, not in MODULES: {unknown}"


@pytest.mark.parametrize("module", MODULES)
def test_docstrings(module):
    bad = {name: missing for name, obj in _OBJECTS.get(module, []) if (missing := missing_sections(obj))}
    assert not bad, "\n".join(f"{name}: {'; '.join(p)}" for name, p in bad.items())


def _has_examples(obj) -> bool:
    doc, _ = _parse(obj)
    return doc is not None and any(line.strip() for line in doc["Examples"])


@pytest.mark.parametrize("module", MODULES)
def test_every_public_function_and_class_has_examples(module):
    """An ``Examples`` section in the docstring of each function and class (its methods aside),
    run by test_examples_run."""
    missing = [name for name, obj in _OBJECTS.get(module, [])
               if name not in EXAMPLES_PENDING and not _has_examples(obj)]
    assert not missing, f"no Examples section: {missing}"


def test_the_pending_examples_are_current():
    """Each name of EXAMPLES_PENDING is a public name of MODULES that still has no example."""
    objects = {name: obj for module in MODULES for name, obj in _OBJECTS.get(module, [])}
    unknown = [name for name in EXAMPLES_PENDING if name not in objects]
    assert not unknown, f"not public functions or classes of MODULES: {unknown}"
    done = [name for name in EXAMPLES_PENDING if _has_examples(objects[name])]
    assert not done, f"these have examples now; remove them from EXAMPLES_PENDING: {done}"
    assert all(reason.strip() for reason in EXAMPLES_PENDING.values())


# examples that run the paper's whole job (37 s on busy cores; the CLI's reproduce test and the
# README's first command run it in the quick run too): among the slow tests
SLOW_EXAMPLES = {"polyctl.paper.figures.reproduce"}


def _doctests():
    finder = doctest.DocTestFinder(exclude_empty=True)
    for mod in package_modules():
        for test in finder.find(mod, mod.__name__):
            if test.examples:
                marks = [pytest.mark.slow] if test.name in SLOW_EXAMPLES else []
                yield pytest.param(test, id=test.name, marks=marks)


@pytest.mark.parametrize("test", list(_doctests()))
def test_examples_run(test):
    """Each docstring's examples, as doctests (deterministic, each well under a second)."""
    test.globs = {"np": np, "pc": pc, **test.globs}
    runner = doctest.DocTestRunner(optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    out = []
    np_opts = np.get_printoptions()
    try:
        np.set_printoptions(legacy=False)
        runner.run(test, out=out.append)
    finally:
        np.set_printoptions(**np_opts)
    assert runner.failures == 0, "".join(out)


def test_the_simulate_page_lists_what_the_engines_run():
    """The API page of simulate is its docstring: its controllers are the library's, per engine."""
    import re

    from polyctl.sim import engines, loops
    from polyctl.sim.simulation import simulate

    doc = simulate.__doc__
    listed = re.search(r"controller : \{([^}]*)\}", doc).group(1)
    assert [c.strip().strip('"') for c in listed.split(",")] == list(loops.CONTROLLERS)
    text = " ".join(doc.split())
    digital = engines.get_engine("digital").controllers
    said = re.search(r'the ``"digital"`` engine runs (.*?) \(', text).group(1)
    assert re.findall(r'``"(\w+)"``', said) == list(digital)
    for name in ("sampled", "interconnect"):
        assert engines.get_engine(name).controllers == loops.CONTROLLERS
