"""A translator of the scalar per-sample Python of :mod:`polyctl.compiled` into C99.

It reads a kernel function's own source (``inspect.getsource``, through numba's ``py_func``)
and writes the same arithmetic, operation by operation and in the same order, as one ``static``
C function. It accepts only the restricted Python those kernels are written in, and refuses
anything else with a :class:`TypeError` naming the construct and the line:

- scalars (``real``, or ``int``/``bool`` where the value is an integer or a truth value), 1-D
  arrays (``real *``) and fixed-size 2-D arrays (``real m[n][n]``), with the parameter kinds
  given by the caller; ``np.empty(n)`` and ``np.empty((n, n))`` become local arrays;
- ``for i in range(...)``, ``if``/``elif``/``else``, assignments (tuple unpacking included),
  augmented assignments, conditional expressions, ``and``/``or``/``not``, chained comparisons;
- ``min``/``max`` (with Python's order: ``min(a, b)`` is ``b`` only when ``b < a``), ``abs``,
  ``int``, ``math.sqrt``/``exp``/``expm1``/``log``/``isinf``/``isfinite``/``isnan``, ``x ** 2``,
  ``np.inf``; ``np.linalg.eigvalsh(R)[0]`` of a symmetric 4 x 4 matrix is a generated Jacobi
  eigenvalue routine (the one place where the C is not the same operations);
- calls of other translated functions; a slice ``a[i:j]`` passed to one is ``&a[i]``; a tuple
  return becomes an out-array parameter ``ret``.

Floating-point literals get the suffix ``f`` and the math functions their ``float`` forms in
single precision, so that no expression is silently computed in ``double``.
"""

from __future__ import annotations

import ast
import inspect
import textwrap

__all__ = ["Translator", "KernelSpec"]

#: C names that a Python local may not keep.
_RESERVED = {"free", "int", "float", "double", "char", "short", "long", "signed", "unsigned",
             "const", "static", "register", "auto", "extern", "volatile", "restrict", "inline",
             "switch", "case", "default", "goto", "break", "continue", "return", "while", "do",
             "for", "if", "else", "struct", "union", "enum", "typedef", "sizeof", "void", "real",
             "exp", "log", "sqrt", "fabs", "bool", "true", "false", "isinf", "isnan"}

_MATH1 = {"sqrt": "sqrt", "exp": "exp", "expm1": "expm1", "log": "log"}
_MATHB = {"isinf": "isinf", "isfinite": "isfinite", "isnan": "isnan"}


class KernelSpec:
    """One kernel function to translate, with the C kinds of its parameters.

    Parameters
    ----------
    func : function
        The scalar Python function (a numba dispatcher: its ``py_func``).
    params : dict
        Each parameter name to ``"real"``, ``"int"``, ``"bool"``, ``("arr", n)`` (a 1-D array
        of reals, ``n`` None for unknown) or ``("mat", n, m)``.

    Raises
    ------
    TypeError
        ``params`` not naming exactly the function's parameters.

    Examples
    --------
    >>> from polyctl import compiled
    >>> spec = KernelSpec(compiled._gate, {"d": "real", "gs": ("arr", 3), "gc": ("arr", 9)})
    >>> spec.name, spec.order
    ('gate', ['d', 'gs', 'gc'])
    """

    def __init__(self, func, params: dict):
        self.func = getattr(func, "py_func", func)
        self.name = self.func.__name__.lstrip("_")
        self.params = dict(params)
        src = textwrap.dedent(inspect.getsource(self.func))
        self.tree = ast.parse(src).body[0]
        names = [a.arg for a in self.tree.args.args]
        if set(names) != set(self.params) or len(names) != len(self.params):
            raise TypeError(f"{self.func.__name__}: parameters {names} do not match the spec "
                            f"{sorted(self.params)}")
        self.order = names
        self.returns = None      # None, "real", "bool", "int" or ("tuple", n)
        self.written = set()     # array parameters the function writes (not const)
        self.c_name = ""


def _unsupported(node, what):
    return TypeError(f"line {getattr(node, 'lineno', '?')}: {what} is not supported by the C "
                     f"translator")


class Translator:
    """Translate kernel functions to C99 for one precision and one name prefix.

    Parameters
    ----------
    prefix : str
        Prefix of the C functions (``PREFIX_gate``, ...).
    single : bool
        ``float`` arithmetic (literals suffixed ``f``, ``sqrtf``, ...) instead of ``double``.

    Examples
    --------
    >>> from polyctl import compiled
    >>> tr = Translator("demo", single=True)
    >>> c = tr.add(KernelSpec(compiled._gate, {"d": "real", "gs": ("arr", 3), "gc": ("arr", 9)}))
    >>> c.splitlines()[1]
    'static bool demo_gate(real d, real *gs, const real *gc)'
    >>> tr.lit(0.5), tr.fn("sqrt")
    ('0.5f', 'sqrtf')
    """

    def __init__(self, prefix: str, single: bool):
        self.prefix = prefix
        self.single = single
        self.specs: dict[str, KernelSpec] = {}
        self.uses_eig = False
        self.uses_sq = False

    # -- literals and helpers -------------------------------------------------------------------
    def lit(self, v: float) -> str:
        """A real literal, suffixed in single precision.

        Parameters
        ----------
        v : float
            The value (inf allowed: ``INFINITY``).

        Returns
        -------
        str
            The C literal, round-tripping in double.

        Raises
        ------
        ValueError
            A NaN.

        Examples
        --------
        >>> Translator("x", False).lit(1e-12), Translator("x", True).lit(-2.0)
        ('1e-12', '(-2.0f)')
        """
        v = float(v)
        if v != v:
            raise ValueError("a NaN constant cannot be baked into the C code")
        if v in (float("inf"), float("-inf")):
            return "INFINITY" if v > 0 else "(-INFINITY)"
        s = repr(v)
        if "e" not in s and "." not in s:
            s += ".0"
        if s.startswith("-"):
            return f"({s}{'f' if self.single else ''})"
        return s + ("f" if self.single else "")

    def fn(self, base: str) -> str:
        """A libm function in this precision.

        Parameters
        ----------
        base : str
            The double version's name.

        Returns
        -------
        str
            ``base`` or ``base + "f"``.

        Examples
        --------
        >>> Translator("x", True).fn("expm1")
        'expm1f'
        """
        return base + ("f" if self.single else "")

    # -- translation of one function ------------------------------------------------------------
    def add(self, spec: KernelSpec) -> str:
        """Translate one function (the functions it calls added before it).

        Parameters
        ----------
        spec : KernelSpec
            The function and its parameter kinds.

        Returns
        -------
        str
            The C definition (a ``static`` function).

        Raises
        ------
        TypeError
            A construct outside the supported subset (named, with its line).

        Examples
        --------
        See :class:`Translator`.

        >>> Translator("x", False).specs
        {}
        """
        spec.c_name = f"{self.prefix}_{spec.name}"
        self._spec = spec
        self._types = {}
        for p, kind in spec.params.items():
            self._types[p] = kind
        self._locals = {}          # name -> kind, declared at the top
        self._scratch = []         # (cname, kind) of hoisted np.empty arguments
        self._rets = []            # (cname, n) of tuple-returning call buffers
        self._nscratch = 0
        body = [s for s in spec.tree.body
                if not (isinstance(s, ast.Expr) and isinstance(s.value, ast.Constant)
                        and isinstance(s.value.value, str))]
        self._infer(body)
        self._scratch, self._rets, self._nscratch = [], [], 0  # inference made some already
        # locals never read: not declared, their assignments dropped (Python's "_")
        self._loaded = {n.id for n in ast.walk(spec.tree)
                        if isinstance(n, ast.Name) and isinstance(n.ctx, ast.Load)}
        lines = self._block(body, 1)
        # signature
        args = []
        for p in spec.order:
            kind = spec.params[p]
            cn = self._cname(p)
            if kind in ("real", "int", "bool"):
                args.append(f"{'real' if kind == 'real' else kind} {cn}")
            elif kind[0] == "arr":
                const = "" if p in spec.written else "const "
                args.append(f"{const}real *{cn}")
            else:
                args.append(f"real {cn}[{kind[1]}][{kind[2]}]")
        ret = spec.returns
        if isinstance(ret, tuple):
            args.append("real *ret")
            rtype = "void"
        else:
            rtype = {None: "void", "real": "real", "bool": "bool", "int": "int"}[ret]
        decl = []
        for name, kind in self._locals.items():
            if name not in self._loaded:
                continue
            cn = self._cname(name)
            if kind in ("real", "int", "bool"):
                decl.append(f"    {kind} {cn};")
            elif kind[0] == "arr":
                decl.append(f"    real {cn}[{kind[1]}];")
            else:
                decl.append(f"    real {cn}[{kind[1]}][{kind[2]}];")
        for cn, kind in self._scratch:
            decl.append(f"    real {cn}[{kind[1]}]" + (f"[{kind[2]}];" if kind[0] == "mat" else ";"))
        for cn, n in self._rets:
            decl.append(f"    real {cn}[{n}];")
        doc = ast.get_docstring(spec.tree) or ""
        head = (doc.strip().splitlines()[0] if doc else "").replace("*/", "* /").replace("/*", "/ *")
        out = [f"/* {spec.tree.name} of {spec.func.__module__} (translated): {head} */",
               f"static {rtype} {spec.c_name}({', '.join(args)})", "{"]
        out += decl + lines
        out.append("}")
        # callable from the functions added after it only: no recursion can be written
        self.specs[spec.tree.name] = spec
        return "\n".join(out)

    def _cname(self, name: str) -> str:
        return name + "_" if name in _RESERVED else name

    # -- type inference (first pass) ------------------------------------------------------------
    def _infer(self, stmts):
        for s in stmts:
            if isinstance(s, ast.Assign):
                if len(s.targets) != 1:
                    raise _unsupported(s, "chained assignment")
                self._infer_assign(s.targets[0], s.value)
            elif isinstance(s, ast.AugAssign):
                if isinstance(s.target, ast.Name) and s.target.id not in self._types:
                    raise _unsupported(s, f"augmented assignment to undefined {s.target.id}")
                self._mark_written(s.target)
            elif isinstance(s, ast.If):
                self._infer(s.body)
                self._infer(s.orelse)
            elif isinstance(s, ast.For):
                if not isinstance(s.target, ast.Name):
                    raise _unsupported(s, "a loop target that is not a name")
                self._types[s.target.id] = "int"
                self._infer(s.body)
            elif isinstance(s, ast.Return):
                self._infer_return(s)
            elif isinstance(s, (ast.Expr, ast.Pass)):
                pass
            else:
                raise _unsupported(s, type(s).__name__)
            self._mark_calls(s)

    def _mark_calls(self, s):
        """Array parameters passed to a callee that writes them are written here too."""
        for node in ast.walk(s):
            if isinstance(node, ast.Call) and isinstance(node.func, ast.Name) \
                    and node.func.id in self.specs:
                callee = self.specs[node.func.id]
                for p, a in zip(callee.order, node.args):
                    if p in callee.written:
                        base = a.value if isinstance(a, ast.Subscript) else a
                        if isinstance(base, ast.Name):
                            self._spec.written.add(base.id)

    def _mark_written(self, target):
        if isinstance(target, ast.Subscript):
            base = target.value
            if isinstance(base, ast.Name):
                self._spec.written.add(base.id)

    def _declare(self, name, kind, node):
        if name in self._spec.params:
            return
        old = self._locals.get(name)
        if old is None:
            self._locals[name] = kind
            self._types[name] = kind
        elif old != kind:
            if {old, kind} <= {"real", "int"}:
                self._locals[name] = self._types[name] = "real"
            else:
                raise _unsupported(node, f"{name} changing kind from {old} to {kind}")

    def _infer_assign(self, target, value):
        if isinstance(target, ast.Name):
            if isinstance(value, ast.Call) and self._is_np(value.func, "empty"):
                self._declare(target.id, self._empty_kind(value), value)
            else:
                self._declare(target.id, self._kind(value), value)
        elif isinstance(target, ast.Subscript):
            self._mark_written(target)
        elif isinstance(target, ast.Tuple):
            kinds = self._tuple_kinds(value, len(target.elts))
            for t, k in zip(target.elts, kinds):
                if not isinstance(t, ast.Name):
                    raise _unsupported(t, "a tuple target that is not a name")
                self._declare(t.id, k, value)
        else:
            raise _unsupported(target, type(target).__name__)

    def _tuple_kinds(self, value, n):
        if isinstance(value, ast.Tuple):
            if len(value.elts) != n:
                raise _unsupported(value, "unpacking of a different length")
            return [self._kind(e) for e in value.elts]
        if isinstance(value, ast.IfExp):
            a = self._tuple_kinds(value.body, n)
            b = self._tuple_kinds(value.orelse, n)
            return ["real" if "real" in (x, y) else x for x, y in zip(a, b)]
        if isinstance(value, ast.Call) and isinstance(value.func, ast.Name) \
                and value.func.id in self.specs:
            r = self.specs[value.func.id].returns
            if not (isinstance(r, tuple) and r[1] == n):
                raise _unsupported(value, f"unpacking {n} values from {value.func.id}")
            return ["real"] * n
        raise _unsupported(value, "this tuple value")

    def _infer_return(self, s):
        spec = self._spec
        if s.value is None:
            kind = None
        elif isinstance(s.value, ast.Tuple):
            kind = ("tuple", len(s.value.elts))
        else:
            kind = self._kind(s.value)
        if spec.returns is None:
            spec.returns = kind
        elif spec.returns != kind:
            if {spec.returns, kind} <= {"real", "int"}:
                spec.returns = "real"
            else:
                raise _unsupported(s, f"returns of different kinds {spec.returns} and {kind}")

    def _empty_kind(self, call):
        if len(call.args) != 1:
            raise _unsupported(call, "np.empty without one shape argument")
        a = call.args[0]
        if isinstance(a, ast.Constant) and isinstance(a.value, int):
            return ("arr", a.value)
        if isinstance(a, ast.Tuple) and len(a.elts) == 2 and all(
                isinstance(e, ast.Constant) and isinstance(e.value, int) for e in a.elts):
            return ("mat", a.elts[0].value, a.elts[1].value)
        raise _unsupported(call, "np.empty of a shape that is not constant")

    @staticmethod
    def _is_np(func, attr, mod=("np", "numpy")):
        return (isinstance(func, ast.Attribute) and func.attr == attr
                and isinstance(func.value, ast.Name) and func.value.id in mod)

    def _kind(self, node) -> str:
        """The C kind of an expression: "real", "int" or "bool"."""
        return self._expr(node)[1]

    # -- statements -----------------------------------------------------------------------------
    def _block(self, stmts, depth):
        out = []
        for s in stmts:
            out += self._stmt(s, depth)
        return out

    def _stmt(self, s, depth):
        ind = "    " * depth
        if isinstance(s, ast.Expr):
            if isinstance(s.value, ast.Constant):
                return []
            code, _ = self._expr(s.value)
            return [f"{ind}(void){code};" if not isinstance(s.value, ast.Call) else f"{ind}{code};"]
        if isinstance(s, ast.Pass):
            return []
        if isinstance(s, ast.Assign):
            return self._assign(s.targets[0], s.value, ind)
        if isinstance(s, ast.AugAssign):
            op = self._binop_symbol(s.op, s)
            t, tk = self._target(s.target)
            v, vk = self._expr(s.value)
            v = self._as(v, vk, s.value, tk)
            return [f"{ind}{t} {op}= {v};"]
        if isinstance(s, ast.If):
            return self._if(s, depth)
        if isinstance(s, ast.For):
            it = s.iter
            if not (isinstance(it, ast.Call) and isinstance(it.func, ast.Name)
                    and it.func.id == "range" and 1 <= len(it.args) <= 3 and not s.orelse):
                raise _unsupported(s, "a loop that is not over range(...)")
            lo, hi = ("0", it.args[0]) if len(it.args) == 1 else (it.args[0], it.args[1])
            lo_c = lo if isinstance(lo, str) else self._int_expr(lo)
            hi_c = self._int_expr(hi)
            inc = "++{v}"
            if len(it.args) == 3:
                st = it.args[2]
                if not (isinstance(st, ast.Constant) and isinstance(st.value, int) and st.value > 0):
                    raise _unsupported(s, "a range step that is not a positive constant")
                inc = "{v} += " + str(st.value)
            v = self._cname(s.target.id)
            out = [f"{ind}for (int {v} = {lo_c}; {v} < {hi_c}; {inc.format(v=v)}) {{"]
            out += self._block(s.body, depth + 1)
            out.append(f"{ind}}}")
            return out
        if isinstance(s, ast.Return):
            return self._return(s, ind)
        raise _unsupported(s, type(s).__name__)

    def _int_expr(self, node):
        code, kind = self._expr(node)
        if kind != "int":
            raise _unsupported(node, "a loop bound that is not an integer")
        return code

    def _if(self, s, depth, prefix="if"):
        ind = "    " * depth
        cond = self._cond(s.test)
        out = [f"{ind}{prefix} ({cond}) {{"]
        out += self._block(s.body, depth + 1)
        if s.orelse:
            if len(s.orelse) == 1 and isinstance(s.orelse[0], ast.If):
                sub = self._if(s.orelse[0], depth, "} else if")
                out += sub
                return out
            out.append(f"{ind}}} else {{")
            out += self._block(s.orelse, depth + 1)
        elif prefix != "if":  # an else-if chain ends in an else (MISRA 15.7)
            out.append(f"{ind}}} else {{")
            out.append(f"{ind}    /* no other case */")
        out.append(f"{ind}}}")
        return out

    def _cond(self, node):
        code, kind = self._expr(node)
        if kind == "real":
            return f"{code} != {self.lit(0.0)}"
        return code

    def _target(self, t):
        if isinstance(t, ast.Name):
            return self._cname(t.id), self._types[t.id]
        if isinstance(t, ast.Subscript):
            return self._expr(t)
        raise _unsupported(t, "this assignment target")

    def _assign(self, target, value, ind):
        if isinstance(target, ast.Name) and isinstance(value, ast.Call) \
                and self._is_np(value.func, "empty"):
            return []  # a local array, declared at the top
        if isinstance(target, ast.Tuple):
            names = [e.id for e in target.elts]
            if isinstance(value, ast.Call):
                code, _ = self._call(value, ret_buffer=True)
                buf = self._rets[-1][0]
                out = [f"{ind}{code};"]
                out += [f"{ind}{self._cname(n)} = {buf}[{i}];" for i, n in enumerate(names)
                        if n in self._loaded]
                return out
            if isinstance(value, ast.IfExp):
                cond = self._cond(value.test)
                out = [f"{ind}if ({cond}) {{"]
                out += self._assign(target, value.body, ind + "    ")
                out.append(f"{ind}}} else {{")
                out += self._assign(target, value.orelse, ind + "    ")
                out.append(f"{ind}}}")
                return out
            if isinstance(value, ast.Tuple):
                used = {n.id for e in value.elts for n in ast.walk(e) if isinstance(n, ast.Name)}
                vals = []
                for n, e in zip(names, value.elts):
                    c, k = self._expr(e)
                    vals.append(self._as(c, k, e, self._types[n]))
                if used & set(names):
                    raise _unsupported(value, "a tuple assignment that reads its own targets")
                return [f"{ind}{self._cname(n)} = {v};" for n, v in zip(names, vals)
                        if n in self._loaded]
            raise _unsupported(value, "this tuple value")
        if isinstance(target, ast.Name) and target.id not in self._loaded:
            return [f"{ind}{self._expr(value)[0]};"] if isinstance(value, ast.Call) else []
        t, tk = self._target(target)
        v, vk = self._expr(value)
        return [f"{ind}{t} = {self._as(v, vk, value, tk)};"]

    def _return(self, s, ind):
        if s.value is None:
            return [f"{ind}return;"]
        if isinstance(s.value, ast.Tuple):
            out = []
            for i, e in enumerate(s.value.elts):
                c, k = self._expr(e)
                out.append(f"{ind}ret[{i}] = {self._as(c, k, e, 'real')};")
            out.append(f"{ind}return;")
            return out
        c, k = self._expr(s.value)
        return [f"{ind}return {self._as(c, k, s.value, self._spec.returns)};"]

    # -- expressions ----------------------------------------------------------------------------
    def _as(self, code, kind, node, want):
        """``code`` of ``kind`` converted explicitly to ``want``."""
        if want == kind or want is None:
            return code
        if want == "real":
            if isinstance(node, ast.Constant) and not isinstance(node.value, bool):
                return self.lit(node.value)
            if kind == "bool":  # no cast of a truth value to a number (MISRA 10.5)
                return f"({code} ? {self.lit(1.0)} : {self.lit(0.0)})"
            return f"(real)({code})"
        if want == "int" and kind == "bool":
            return f"({code} ? 1 : 0)"
        if want == "bool":
            return f"({code} != 0)"
        raise _unsupported(node, f"converting {kind} to {want}")

    def _binop_symbol(self, op, node):
        sym = {ast.Add: "+", ast.Sub: "-", ast.Mult: "*", ast.Div: "/"}.get(type(op))
        if sym is None:
            raise _unsupported(node, f"operator {type(op).__name__}")
        return sym

    def _expr(self, node):
        if isinstance(node, ast.Constant):
            v = node.value
            if isinstance(v, bool):
                return ("true" if v else "false"), "bool"
            if isinstance(v, int):
                return str(v), "int"
            if isinstance(v, float):
                return self.lit(v), "real"
            raise _unsupported(node, f"constant {v!r}")
        if isinstance(node, ast.Name):
            if node.id not in self._types:
                g = self._spec.func.__globals__.get(node.id)
                if isinstance(g, int) and not isinstance(g, bool):  # a module-level offset
                    return str(g), "int"
                raise _unsupported(node, f"the name {node.id} (not a parameter, a local or a "
                                         f"module-level int)")
            kind = self._types[node.id]
            return self._cname(node.id), (kind if isinstance(kind, str) else kind[0])
        if isinstance(node, ast.Attribute):
            if node.attr == "inf" and isinstance(node.value, ast.Name) \
                    and node.value.id in ("np", "math", "numpy"):
                return "INFINITY", "real"
            if node.attr == "nan" and isinstance(node.value, ast.Name) \
                    and node.value.id in ("np", "math", "numpy"):
                return "NAN", "real"
            raise _unsupported(node, f"attribute {node.attr}")
        if isinstance(node, ast.BinOp):
            if isinstance(node.op, ast.Pow):
                if isinstance(node.right, ast.Constant) and node.right.value == 2:
                    c, k = self._expr(node.left)
                    self.uses_sq = True
                    return f"{self.prefix}_sq({self._as(c, k, node.left, 'real')})", "real"
                raise _unsupported(node, "a power other than ** 2")
            if isinstance(node.op, (ast.FloorDiv, ast.Mod)):
                cl, kl = self._expr(node.left)
                cr, kr = self._expr(node.right)
                if kl != "int" or kr != "int":
                    raise _unsupported(node, "// or % of values that are not integers")
                # C truncates where Python floors: the same for the non-negative counts here
                return f"({cl} {'/' if isinstance(node.op, ast.FloorDiv) else '%'} {cr})", "int"
            sym = self._binop_symbol(node.op, node)
            l = self._expr(node.left)
            r = self._expr(node.right)
            cl, cr, k = self._unify2(l, r, node.left, node.right)
            if k == "int" and sym in ("+", "*") and cl.isdigit() and cr.isdigit():
                # an offset into a constant vector (a named offset plus a literal): one literal,
                # no operation without effect (such as ``0 + 1``) left for the C compiler
                return str(int(cl) + int(cr) if sym == "+" else int(cl) * int(cr)), "int"
            if sym == "/" and k == "int":
                cl, cr, k = (self._as(cl, "int", node.left, "real"),
                             self._as(cr, "int", node.right, "real"), "real")
            return f"({cl} {sym} {cr})", k
        if isinstance(node, ast.UnaryOp):
            c, k = self._expr(node.operand)
            if isinstance(node.op, ast.USub):
                if isinstance(node.operand, ast.Constant):
                    return (self.lit(-node.operand.value) if k == "real" else f"(-{c})"), k
                return f"(-{c})", k
            if isinstance(node.op, ast.Not):
                return f"(!{self._as(c, k, node.operand, 'bool')})", "bool"
            raise _unsupported(node, f"unary {type(node.op).__name__}")
        if isinstance(node, ast.BoolOp):
            sym = "&&" if isinstance(node.op, ast.And) else "||"
            parts = []
            for v in node.values:
                c, k = self._expr(v)
                parts.append(self._as(c, k, v, "bool"))
            return "(" + f" {sym} ".join(parts) + ")", "bool"
        if isinstance(node, ast.Compare):
            syms = {ast.Lt: "<", ast.LtE: "<=", ast.Gt: ">", ast.GtE: ">=", ast.Eq: "==",
                    ast.NotEq: "!="}
            parts = []
            left = node.left
            for op, right in zip(node.ops, node.comparators):
                if type(op) not in syms:
                    raise _unsupported(node, f"comparison {type(op).__name__}")
                cl, cr, _ = self._unify2(self._expr(left), self._expr(right), left, right)
                parts.append(f"{cl} {syms[type(op)]} {cr}")
                left = right
            return "(" + " && ".join(parts) + ")", "bool"
        if isinstance(node, ast.IfExp):
            cond = self._cond(node.test)
            ca, cb, k = self._unify2(self._expr(node.body), self._expr(node.orelse),
                                     node.body, node.orelse)
            return f"({cond} ? {ca} : {cb})", k
        if isinstance(node, ast.Subscript):
            return self._subscript(node)
        if isinstance(node, ast.Call):
            return self._call(node)
        raise _unsupported(node, type(node).__name__)

    def _unify2(self, a, b, na, nb):
        (ca, ka), (cb, kb) = a, b
        if ka == kb:
            return ca, cb, ka
        if "real" in (ka, kb):
            return self._as(ca, ka, na, "real"), self._as(cb, kb, nb, "real"), "real"
        return self._as(ca, ka, na, "int"), self._as(cb, kb, nb, "int"), "int"

    def _subscript(self, node):
        base = node.value
        if isinstance(base, ast.Call) and self._is_eigvalsh(base.func):
            if not (isinstance(node.slice, ast.Constant) and node.slice.value == 0):
                raise _unsupported(node, "an eigenvalue other than the smallest")
            c, _ = self._expr(base.args[0])
            self.uses_eig = True
            return f"{self.prefix}_eigmin4({c})", "real"
        if not isinstance(base, ast.Name):
            raise _unsupported(node, "indexing something that is not a name")
        kind = self._types.get(base.id)
        if not isinstance(kind, tuple):
            raise _unsupported(node, f"indexing the scalar {base.id}")
        sl = node.slice
        if isinstance(sl, ast.Tuple):
            if kind[0] != "mat" or len(sl.elts) != 2:
                raise _unsupported(node, f"two indices on {base.id}")
            i = self._int_expr(sl.elts[0])
            j = self._int_expr(sl.elts[1])
            return f"{self._cname(base.id)}[{i}][{j}]", "real"
        if isinstance(sl, ast.Slice):
            raise _unsupported(node, "a slice outside a call argument")
        if kind[0] != "arr":
            raise _unsupported(node, f"one index on the matrix {base.id}")
        return f"{self._cname(base.id)}[{self._int_expr(sl)}]", "real"

    def _is_eigvalsh(self, func):
        return (isinstance(func, ast.Attribute) and func.attr == "eigvalsh"
                and isinstance(func.value, ast.Attribute) and func.value.attr == "linalg")

    def _call(self, node, ret_buffer=False):
        f = node.func
        if node.keywords:
            raise _unsupported(node, "keyword arguments")
        if isinstance(f, ast.Name):
            name = f.id
            if name in ("min", "max") and len(node.args) == 2:
                ca, cb, k = self._unify2(self._expr(node.args[0]), self._expr(node.args[1]),
                                         node.args[0], node.args[1])
                if k != "real":
                    raise _unsupported(node, f"{name} of integers")
                return f"{self.prefix}_{name}({ca}, {cb})", "real"
            if name == "abs" and len(node.args) == 1:
                c, k = self._expr(node.args[0])
                return f"{self.fn('fabs')}({self._as(c, k, node.args[0], 'real')})", "real"
            if name == "int" and len(node.args) == 1:
                c, k = self._expr(node.args[0])
                return f"((int)({c}))", "int"
            if name == "float" and len(node.args) == 1:
                c, k = self._expr(node.args[0])
                return self._as(c, k, node.args[0], "real"), "real"
            if name in self.specs:
                return self._user_call(node, self.specs[name], ret_buffer)
            raise _unsupported(node, f"a call of {name}")
        if isinstance(f, ast.Attribute) and isinstance(f.value, ast.Name) and f.value.id == "math":
            if f.attr in _MATH1 and len(node.args) == 1:
                c, k = self._expr(node.args[0])
                return f"{self.fn(_MATH1[f.attr])}({self._as(c, k, node.args[0], 'real')})", "real"
            if f.attr in _MATHB and len(node.args) == 1:
                c, k = self._expr(node.args[0])
                return f"({_MATHB[f.attr]}({self._as(c, k, node.args[0], 'real')}) != 0)", "bool"
        raise _unsupported(node, f"a call of {ast.unparse(f)}")

    def _user_call(self, node, callee, ret_buffer):
        if len(node.args) != len(callee.order):
            raise _unsupported(node, f"{callee.tree.name} with {len(node.args)} arguments")
        args = []
        for p, a in zip(callee.order, node.args):
            kind = callee.params[p]
            if isinstance(kind, tuple):
                if isinstance(a, ast.Call) and self._is_np(a.func, "empty"):
                    ek = self._empty_kind(a)
                    cn = f"scratch{self._nscratch}"
                    self._nscratch += 1
                    self._scratch.append((cn, ek))
                    args.append(cn)
                elif isinstance(a, ast.Subscript) and isinstance(a.slice, ast.Slice):
                    lo = a.slice.lower
                    start = "0" if lo is None else self._int_expr(lo)
                    args.append(f"&{self._cname(a.value.id)}[{start}]")
                elif isinstance(a, ast.Name):
                    args.append(self._cname(a.id))
                else:
                    raise _unsupported(a, f"this array argument for {p}")
            else:
                c, k = self._expr(a)
                args.append(self._as(c, k, a, kind))
        r = callee.returns
        if isinstance(r, tuple):
            if not ret_buffer:
                raise _unsupported(node, f"{callee.tree.name} (returns a tuple) inside an expression")
            cn = f"ret{len(self._rets)}"
            self._rets.append((cn, r[1]))
            args.append(cn)
            return f"{callee.c_name}({', '.join(args)})", "void"
        return f"{callee.c_name}({', '.join(args)})", (r or "void")

    # -- support routines -----------------------------------------------------------------------
    def helpers(self) -> str:
        """The helper functions the translated code calls.

        Returns
        -------
        str
            C definitions of ``PREFIX_min``, ``PREFIX_max`` and, where used, ``PREFIX_sq`` and
            the Jacobi routine ``PREFIX_eigmin4``.

        Examples
        --------
        >>> "x_min" in Translator("x", False).helpers()
        True
        """
        p = self.prefix
        L = self.lit
        out = [
            "/* min and max with Python's order: the first argument unless the second is "
            "strictly smaller (larger) */",
            f"static real {p}_min(real a, real b) {{ return (b < a) ? b : a; }}",
            f"static real {p}_max(real a, real b) {{ return (b > a) ? b : a; }}",
        ]
        if self.uses_sq:
            out.append(f"static real {p}_sq(real a) {{ return a * a; }}")
        if self.uses_eig:
            out.append(textwrap.dedent(f"""\
                /* The smallest eigenvalue of a symmetric 4 x 4 matrix (cyclic Jacobi rotations, a
                   fixed number of sweeps; numpy.linalg.eigvalsh(R)[0] in the Python). */
                static real {p}_eigmin4(real R[4][4])
                {{
                    real a[4][4];
                    real lam;
                    for (int i = 0; i < 4; ++i) {{
                        for (int j = 0; j < 4; ++j) {{
                            a[i][j] = R[i][j];
                        }}
                    }}
                    for (int sweep = 0; sweep < 12; ++sweep) {{
                        real off = {L(0.0)};
                        for (int i = 0; i < 4; ++i) {{
                            for (int j = i + 1; j < 4; ++j) {{
                                off += (a[i][j] * a[i][j]);
                            }}
                        }}
                        if (off == {L(0.0)}) {{
                            break;
                        }}
                        for (int pp = 0; pp < 3; ++pp) {{
                            for (int q = pp + 1; q < 4; ++q) {{
                                real apq = a[pp][q];
                                if (apq != {L(0.0)}) {{
                                    real theta = (a[q][q] - a[pp][pp]) / ({L(2.0)} * apq);
                                    real t = {L(1.0)} / ({self.fn('fabs')}(theta)
                                        + {self.fn('sqrt')}((theta * theta) + {L(1.0)}));
                                    real c;
                                    real sn;
                                    if (theta < {L(0.0)}) {{
                                        t = -t;
                                    }}
                                    c = {L(1.0)} / {self.fn('sqrt')}((t * t) + {L(1.0)});
                                    sn = t * c;
                                    for (int k = 0; k < 4; ++k) {{
                                        real akp = a[k][pp];
                                        real akq = a[k][q];
                                        a[k][pp] = (c * akp) - (sn * akq);
                                        a[k][q] = (sn * akp) + (c * akq);
                                    }}
                                    for (int k = 0; k < 4; ++k) {{
                                        real apk = a[pp][k];
                                        real aqk = a[q][k];
                                        a[pp][k] = (c * apk) - (sn * aqk);
                                        a[q][k] = (sn * apk) + (c * aqk);
                                    }}
                                }}
                            }}
                        }}
                    }}
                    lam = a[0][0];
                    for (int i = 1; i < 4; ++i) {{
                        lam = (a[i][i] < lam) ? a[i][i] : lam;
                    }}
                    return lam;
                }}"""))
        return "\n".join(out)
