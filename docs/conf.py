"""Sphinx configuration of the polyctl documentation.

Build from the repository root with ``python -m sphinx -W -b html docs docs/_build/html``. The
build needs no network: the notebooks run on the local kernel, the API pages are generated from
the package's ``__all__``, and intersphinx uses only inventories stored in ``docs/_inventories``.
"""

from __future__ import annotations

import ast
import importlib
import inspect
import os
import pathlib
import pkgutil
import shutil

os.environ.setdefault("MPLBACKEND", "Agg")

import polyctl  # noqa: E402

DOCS = pathlib.Path(__file__).resolve().parent
ROOT = DOCS.parent

project = "polyctl"
author = "polyctl developers"
copyright = "polyctl developers"
release = polyctl.__version__
version = release

extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "sphinx.ext.mathjax",
    "sphinx.ext.viewcode",
    "sphinx.ext.intersphinx",
    "sphinx.ext.extlinks",
    "numpydoc",
    "myst_nb",
]

source_suffix = {".rst": "restructuredtext", ".md": "myst-nb", ".ipynb": "myst-nb"}
exclude_patterns = ["_build", "paper_corrections.md", "Thumbs.db", ".DS_Store"]
templates_path = ["_templates"]
html_theme = "furo"
html_title = f"polyctl {release}"

# -- API reference --------------------------------------------------------------------------------
autosummary_generate = True
autosummary_imported_members = False
autodoc_default_options = {"member-order": "bysource"}
autodoc_typehints = "none"  # the numpydoc sections carry the types
numpydoc_show_class_members = False
numpydoc_class_members_toctree = False
numpydoc_xref_param_type = False
add_module_names = False

# -- notebooks ------------------------------------------------------------------------------------
nb_execution_mode = os.environ.get("POLYCTL_DOCS_EXECUTE", "cache")
nb_execution_cache_path = str(DOCS / "_build" / ".jupyter_cache")
nb_execution_timeout = 600  # [s] per cell; the six notebooks take a few minutes together
nb_execution_raise_on_error = True
nb_merge_streams = True
myst_enable_extensions = ["dollarmath", "amsmath"]
myst_heading_anchors = 3

# -- links to other projects, without the network ---------------------------------------------------
#: Where each project's documentation lives; its inventory is used only when stored locally as
#: ``docs/_inventories/<name>.inv`` (a build never fetches one), so an offline build is warning-free.
_PROJECTS = {
    "python": "https://docs.python.org/3/",
    "control": "https://python-control.readthedocs.io/en/stable/",
    "numpy": "https://numpy.org/doc/stable/",
    "scipy": "https://docs.scipy.org/doc/scipy/",
    "matplotlib": "https://matplotlib.org/stable/",
    "sympy": "https://docs.sympy.org/latest/",
}
intersphinx_mapping = {
    name: (url, str(DOCS / "_inventories" / f"{name}.inv"))
    for name, url in _PROJECTS.items()
    if (DOCS / "_inventories" / f"{name}.inv").is_file()
}
intersphinx_timeout = 1  # [s]; only local files are ever read
extlinks = {
    "ctdoc": (_PROJECTS["control"] + "%s", "%s"),
    "npdoc": (_PROJECTS["numpy"] + "%s", "%s"),
    "spdoc": (_PROJECTS["scipy"] + "%s", "%s"),
    "mpldoc": (_PROJECTS["matplotlib"] + "%s", "%s"),
    "sympydoc": (_PROJECTS["sympy"] + "%s", "%s"),
}


# -- generated pages --------------------------------------------------------------------------------
def public_modules() -> list[str]:
    """The package and every module of it whose name has no leading underscore."""
    names = ["polyctl"]
    for info in pkgutil.walk_packages(polyctl.__path__, prefix="polyctl."):
        if not any(part.startswith("_") for part in info.name.split(".")):
            names.append(info.name)
    return names


def _assigns(module, name: str) -> bool:
    try:
        tree = ast.parse(inspect.getsource(module))
    except (OSError, TypeError):
        return False
    for node in tree.body:
        targets = node.targets if isinstance(node, ast.Assign) else (
            [node.target] if isinstance(node, ast.AnnAssign) else [])
        if any(isinstance(t, ast.Name) and t.id == name for t in targets):
            return True
    return False


def home_of(module, name: str) -> str:
    """The dotted path where the public ``module.name`` is defined (and gets its page)."""
    obj = getattr(module, name)
    if inspect.ismodule(obj):
        return obj.__name__
    home = getattr(obj, "__module__", None)
    if (inspect.isclass(obj) or inspect.isfunction(obj)) and home and home.startswith("polyctl"):
        return f"{home}.{obj.__qualname__}"
    for candidate in public_modules():  # data: the module whose code assigns it
        mod = importlib.import_module(candidate)
        if name in getattr(mod, "__all__", ()) and getattr(mod, name) is obj and _assigns(mod, name):
            return f"{candidate}.{name}"
    return f"{module.__name__}.{name}"


def _title(text: str, char: str = "=") -> str:
    return f"{text}\n{char * len(text)}\n"


def write_api_pages() -> None:
    """``docs/api/<module>.rst`` for every public module: its docstring, a page for each name it
    defines in ``__all__``, links to the names it re-exports and to its submodules."""
    out = DOCS / "api"
    shutil.rmtree(out, ignore_errors=True)
    out.mkdir()
    modules = public_modules()
    for modname in modules:
        mod = importlib.import_module(modname)
        own, reexported, submodules = [], [], []
        for name in getattr(mod, "__all__", ()):
            home = home_of(mod, name)
            if inspect.ismodule(getattr(mod, name)):
                submodules.append(home)
            elif home.rsplit(".", 1)[0] == modname or home == f"{modname}.{name}":
                own.append(home.removeprefix(modname + "."))
            else:  # relative to the page's module where it is inside it
                reexported.append(home.removeprefix(modname + "."))
        lines = [f".. _api-{modname}:\n\n", _title(f"``{modname}``"), f"\n.. automodule:: {modname}\n",
                 "   :no-members:\n"]
        if own:
            lines += ["\n" + _title("Defined here", "-"), ".. autosummary::\n   :toctree: generated\n",
                      "   :nosignatures:\n\n"] + [f"   {h}\n" for h in own]
        if reexported:
            lines += ["\n" + _title("Re-exported", "-"),
                      "Documented where they are defined.\n\n.. autosummary::\n   :nosignatures:\n\n"]
            lines += [f"   {h}\n" for h in reexported]
        if submodules:
            lines += ["\n" + _title("Modules", "-")]
            lines += [f"- :ref:`{s} <api-{s}>`\n" for s in submodules]
        (out / f"{modname}.rst").write_text("".join(lines))
    index = [_title("API reference"),
             "Every name in ``__all__`` of :mod:`polyctl` and of each of its modules has a page, "
             "in the module that defines it.\n\n",
             ".. toctree::\n   :maxdepth: 1\n\n"] + [f"   {m}\n" for m in modules]
    (out / "index.rst").write_text("".join(index))


def copy_notebooks() -> None:
    """The committed notebooks (without outputs) into ``docs/notebooks``, run by myst-nb."""
    out = DOCS / "notebooks"
    out.mkdir(exist_ok=True)
    wanted = {p.name for p in (ROOT / "notebooks").glob("*.ipynb")}
    for stale in out.glob("*.ipynb"):
        if stale.name not in wanted:
            stale.unlink()
    for name in sorted(wanted):
        src, dst = ROOT / "notebooks" / name, out / name
        if not dst.exists() or dst.read_bytes() != src.read_bytes():
            shutil.copyfile(src, dst)


def examples_source() -> str:
    """MyST text of each ``examples/*.py``, found when the documentation is built."""
    parts = []
    for path in sorted((ROOT / "examples").glob("*.py")):
        summary = (ast.get_docstring(ast.parse(path.read_text())) or "").split("\n\n")[0].strip()
        parts.append(f"\n## `{path.name}`\n\n{summary}\n\n"
                     f"```{{literalinclude}} ../examples/{path.name}\n:language: python\n"
                     f":caption: examples/{path.name}\n```\n")
    if not parts:
        parts.append("\nNo example scripts yet.\n")
    return "".join(parts)


def _add_examples(app, docname, source):
    if docname == "examples":
        source[0] += examples_source()


def _examples_always_outdated(app, env, added, changed, removed):
    return ["examples"] if "examples" in env.found_docs else []


write_api_pages()
copy_notebooks()


#: Docstrings that are not yet valid reST (their modules are being rewritten), shown as plain text
#: until they are; remove an entry when its docstring builds.
VERBATIM_DOCSTRINGS: set[str] = set()


def _verbatim(app, what, name, obj, options, lines):
    if name in VERBATIM_DOCSTRINGS and lines:
        text = inspect.getdoc(obj) or ""
        lines[:] = ["::", ""] + ["    " + line for line in text.splitlines()] + [""]


def setup(app):
    app.connect("autodoc-process-docstring", _verbatim, priority=900)  # after numpydoc
    app.connect("source-read", _add_examples)
    app.connect("env-get-outdated", _examples_always_outdated)
