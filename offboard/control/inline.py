"""CPython's compiler of the laws: a law with its calls of other laws expanded in place.

numba compiles a law's source to machine code, and LLVM inlines the small laws it calls.
CPython runs every call as a frame of its own, and in the in-process loop those frames cost
more than the arithmetic of the small laws they run (issue 13: 26 Python calls per plant step
on paper.yaml, against 14 before the laws were written once). :func:`cpython` gives a law as
a function generated at run time from the same source text (``inspect.getsource`` of the law
and of each law it calls), with each call of another law replaced by that law's body. The
expressions are the law's, evaluated in the same order on the same objects, so the results are
the law's bit for bit (tests/flight/test_inline.py). Nothing is written twice.

A call ``f(a, b, ...)`` is expanded when f is a law (``@law``) called with positional arguments
only, as a statement of its own: ``t = f(...)``, ``t0, t1 = f(...)``, ``return f(...)`` or
``f(...)``, and when f's body has no scope of its own inside (def, lambda, class,
comprehension), no global, nonlocal, import, try, with or yield, and returns only at the end of
a path (not from inside a loop). Any other call stays a call. An argument that is a name or a
constant is put in place of the parameter, unless the law assigns to that parameter; any other
argument is evaluated once, in order, into a local. The expanded law's locals get a fresh
prefix (``_i<n>_``). Its globals are resolved when the function is generated (laws read
modules, functions and constants only): re-binding a law's module attribute afterwards does
not reach a function generated before; :func:`cpython` asked again generates it anew.
"""

from __future__ import annotations

import ast
import builtins
import copy
import functools
import inspect
import itertools
import textwrap

from .compile import LAWS

_REFUSED_NODES = tuple(getattr(ast, n) for n in (
    "FunctionDef", "AsyncFunctionDef", "Lambda", "ClassDef", "ListComp", "SetComp", "DictComp",
    "GeneratorExp", "Global", "Nonlocal", "Import", "ImportFrom", "Try", "TryStar", "With",
    "AsyncWith", "Yield", "YieldFrom", "Await", "Match") if hasattr(ast, n))
_ids = itertools.count()


class _Refused(Exception):
    """This function is not expanded (it stays a call)."""


def _is_law(obj) -> bool:
    return inspect.isfunction(obj) and LAWS.get(f"{obj.__module__}.{obj.__qualname__}") is obj


def _names(node, ctx) -> set[str]:
    return {n.id for n in ast.walk(node) if isinstance(n, ast.Name) and isinstance(n.ctx, ctx)}


def _has_return(node) -> bool:
    return any(isinstance(n, ast.Return) for n in ast.walk(node))


def _tail(stmts: list) -> list:
    """``stmts`` rewritten so that every return ends its path: what follows an ``if`` holding
    a return moves into both of its branches (a copy in one), code after a return goes."""
    out = []
    for i, s in enumerate(stmts):
        if isinstance(s, ast.Return):
            out.append(s)
            return out
        if isinstance(s, ast.If) and _has_return(s):
            rest = stmts[i + 1:]
            s.body = _tail(s.body + rest)
            s.orelse = _tail(s.orelse + copy.deepcopy(rest))
            out.append(s)
            return out
        if _has_return(s):                  # a return inside a loop
            raise _Refused
        out.append(s)
    return out


def _always_returns(stmts: list) -> bool:
    last = stmts[-1] if stmts else None
    if isinstance(last, ast.Return):
        return last.value is not None
    return isinstance(last, ast.If) and _always_returns(last.body) and _always_returns(last.orelse)


class _Rename(ast.NodeTransformer):
    def __init__(self, subst: dict, rename: dict):
        self.subst, self.rename = subst, rename

    def visit_Name(self, node):
        if node.id in self.subst:
            return copy.deepcopy(self.subst[node.id])
        if node.id in self.rename:
            return ast.copy_location(ast.Name(self.rename[node.id], node.ctx), node)
        return node


class _Results(ast.NodeTransformer):
    """The expanded law's returns as the call site's: assignments to its targets, the caller's
    own return, or an expression statement."""

    def __init__(self, kind: str, target):
        self.kind, self.target = kind, target

    def visit_Return(self, node):
        if self.kind == "return":
            return node
        if self.kind == "expr":
            return ast.copy_location(ast.Expr(node.value), node)
        t, v = self.target, node.value
        if isinstance(t, ast.Tuple) and isinstance(v, ast.Tuple) and len(t.elts) == len(v.elts) \
                and not any(isinstance(e, ast.Starred) for e in v.elts):
            # one assignment per element, unless an element reads a target assigned before it
            done: set[str] = set()
            for tk, vk in zip(t.elts, v.elts):
                if _names(vk, ast.Load) & done:
                    break
                done.add(tk.id)
            else:
                return [ast.copy_location(ast.Assign([copy.deepcopy(tk)], vk), node)
                        for tk, vk in zip(t.elts, v.elts)]
        return ast.copy_location(ast.Assign([copy.deepcopy(t)], v), node)


def _site(stmt):
    """(kind, target, callee name, call) when ``stmt`` is a call standing alone, else None."""
    if isinstance(stmt, ast.Assign) and len(stmt.targets) == 1:
        t = stmt.targets[0]
        if isinstance(t, ast.Name) or (isinstance(t, ast.Tuple) and all(
                isinstance(e, ast.Name) for e in t.elts)):
            kind, call = "assign", stmt.value
        else:
            return None
    elif isinstance(stmt, ast.Return):
        kind, t, call = "return", None, stmt.value
    elif isinstance(stmt, ast.Expr):
        kind, t, call = "expr", None, stmt.value
    else:
        return None
    if isinstance(call, ast.Call) and isinstance(call.func, ast.Name):
        return kind, t, call.func.id, call
    return None


class _Expansion:
    """One function's tree with its law calls expanded, and the globals it reads."""

    def __init__(self, fn, active: frozenset = frozenset()):
        if fn in active or fn.__code__.co_freevars:     # (a closure's cells are not ours)
            raise _Refused
        fdef = ast.parse(_source(fn)).body[0]             # a fresh tree, changed in place
        if not isinstance(fdef, ast.FunctionDef):
            raise _Refused
        ast.increment_lineno(fdef, fn.__code__.co_firstlineno - 1)
        fdef.decorator_list = []
        body = fdef.body
        if body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant):
            fdef.body = body[1:] or [ast.Pass()]           # the docstring stays the law's
        fdef.returns = None
        a = fdef.args
        for arg in (*a.posonlyargs, *a.args, *a.kwonlyargs, a.vararg, a.kwarg):
            if arg is not None:
                arg.annotation = None
        if any(isinstance(n, _REFUSED_NODES) for s in fdef.body for n in ast.walk(s)):
            raise _Refused
        self.fn, self.fdef, self.active = fn, fdef, active | {fn}
        self.params = [x.arg for x in (*a.posonlyargs, *a.args)]
        self.simple = not (a.vararg or a.kwarg or a.kwonlyargs)
        stored = _names(fdef, (ast.Store, ast.Del))
        self.assigned_params = stored & set(self.params)  # (a splice assigns only the site's targets)
        self.locals = set(self.params) | {x.arg for x in (*a.kwonlyargs, a.vararg, a.kwarg)
                                          if x is not None} | stored
        g = fn.__globals__
        self.globals: dict = {}
        self.reads: list = []               # (module dict, name, what it held) of every global
        for name in _names(fdef, ast.Load) - self.locals:
            if name in g:
                self.globals[name] = g[name]
            elif hasattr(builtins, name):
                self.globals[name] = getattr(builtins, name)
            else:
                raise _Refused              # a NameError at run time: left to the law itself
            self.reads.append((g, name, g.get(name)))
        self.inlined: set = set()
        fdef.body = self._expand(_tail(fdef.body))
        self.returns = _always_returns(fdef.body)

    def _expand(self, stmts: list) -> list:
        out = []
        for s in stmts:
            if isinstance(s, (ast.If, ast.For, ast.While)):
                s.body = self._expand(s.body)
                s.orelse = self._expand(s.orelse)
            site = _site(s)
            callee = self.globals.get(site[2]) if site and site[2] not in self.locals else None
            if callee is not None and _is_law(callee):
                try:
                    out.extend(self._splice(site, _Expansion(callee, self.active)))
                    continue
                except _Refused:
                    pass
            out.append(s)
        return out

    def _splice(self, site, e: "_Expansion") -> list:
        kind, target, _, call = site
        if not (e.simple and e.returns) or call.keywords or len(call.args) != len(e.params) \
                or any(isinstance(x, ast.Starred) for x in call.args):
            raise _Refused
        n = next(_ids)
        body = e.fdef.body
        pre, subst, rename = [], {}, {}
        for p, arg in zip(e.params, call.args):
            if p not in e.assigned_params and isinstance(arg, (ast.Name, ast.Constant)):
                subst[p] = arg
            else:
                rename[p] = f"_i{n}_{p}"
                pre.append(ast.copy_location(ast.Assign([ast.Name(rename[p], ast.Store())], arg), call))
        for name in e.locals - set(e.params):
            rename[name] = f"_i{n}_{name}"
        merged = dict(self.globals)
        for name, obj in e.globals.items():
            if name in self.locals or merged.get(name, obj) is not obj:
                rename[name] = f"_g{n}_{name}"
                name = rename[name]
            merged[name] = obj
        body = [_Rename(subst, rename).visit(s) for s in body]
        results = _Results(kind, target)
        spliced = []
        for s in body:
            r = results.visit(s)
            spliced.extend(r if isinstance(r, list) else [r])
        self.globals = merged
        self.locals |= set(rename.values()) - set(merged)
        self.inlined |= e.inlined | {e.fn}
        self.reads += e.reads
        return pre + spliced


@functools.lru_cache(maxsize=None)
def _source(fn) -> str:
    return textwrap.dedent(inspect.getsource(fn))


_generated: dict = {}                   # law -> (generated function, the globals it read)


def cpython(fn):
    """``fn`` (a law) as CPython runs it fastest: generated from its source with its calls of
    other laws expanded (module doc). ``__wrapped__`` is ``fn``, ``__inlined__`` the laws
    expanded into it. ``fn`` itself when nothing is expanded or its source cannot be read.

    Generated once, and again when a global it read has been re-bound since (a script that
    wraps a law's module attribute, scripts/finding_mb_tsmc.py): a caller asking for it when
    it starts (a simulation run) gets what the modules hold then."""
    if not _is_law(fn):
        return fn
    hit = _generated.get(fn)
    if hit is not None and all(d.get(name) is obj for d, name, obj in hit[1]):
        return hit[0]
    try:
        e = _Expansion(fn)          # a new tree each time: a splice consumes its callee's
    except (_Refused, OSError, TypeError, SyntaxError):
        return fn
    out = fn
    if e.inlined:
        module = ast.fix_missing_locations(ast.Module(body=[e.fdef], type_ignores=[]))
        ns = {**e.globals, "__builtins__": builtins, "__name__": fn.__module__}
        exec(compile(module, f"<{fn.__module__}.{fn.__qualname__}, laws expanded>", "exec"), ns)
        out = functools.update_wrapper(ns[e.fdef.name], fn)
        out.__inlined__ = frozenset(e.inlined)
    _generated[fn] = (out, e.reads)
    return out
