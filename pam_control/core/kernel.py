"""The kernel form of the hot paths, and :func:`bind`, which gives the pure path its own
specialised copy of a kernel function.

A kernel function is plain Python that numba can compile as it is: module-level, floats,
tuples and arrays, its parameters passed in (a tuple, unpacked by its first statement), every
other kernel function called by its global name. Written so, one source serves both paths:

- the compiled path (:mod:`pam_control.core.sim.compiled`) compiles the functions as written:
  the parameters are arguments, so one compilation (cached on disk) serves every gain and
  every plant;
- the pure path calls :func:`bind`'s copy, in which the parameters are constants of the
  function, as names closed over were before: the interpreter reads them as plain names, and
  a kernel-only argument (a disturbance's table) is replaced by the expression it stands for.

    def law(k, x1, x2):
        c1, c2 = k                       # the first statement: the parameters
        return -c1 * x1 - c2 * x2

    bind(law, (2.0, 3.0))                # def law(x1, x2): return -c1 * x1 - c2 * x2
                                         # with c1 = 2.0 and c2 = 3.0 its globals
"""

from __future__ import annotations

import ast
import functools
import inspect
import textwrap
from collections.abc import Callable, Mapping, Sequence
from typing import Any


class _Drop(ast.NodeTransformer):
    """Kernel-only arguments removed from the calls that pass them on."""

    def __init__(self, names: set[str]) -> None:
        self.names = names

    def visit_Call(self, node: ast.Call) -> ast.AST:
        node.args = [a for a in node.args
                     if not (isinstance(a, ast.Name) and a.id in self.names)]
        return self.generic_visit(node)


class _Inline(ast.NodeTransformer):
    """Calls of the named functions replaced by an expression, or, for None, dropped from the
    sum they are a term of (``a + f(...)`` becomes ``a``)."""

    def __init__(self, inline: Mapping[str, ast.expr | None]) -> None:
        self.inline = inline
        self.done: set[str] = set()

    def _name(self, node: ast.AST) -> str | None:
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Name) \
                and node.func.id in self.inline:
            return node.func.id
        return None

    def visit_BinOp(self, node: ast.BinOp) -> ast.AST:
        name = self._name(node.right)
        if name is not None and self.inline[name] is None and isinstance(node.op, ast.Add):
            self.done.add(name)
            return self.visit(node.left)
        return self.generic_visit(node)

    def visit_Call(self, node: ast.Call) -> ast.AST:
        name = self._name(node)
        if name is None:
            return self.generic_visit(node)
        expr = self.inline[name]
        if expr is None:
            raise TypeError(f'bind: {name}(...) can be dropped only as the last term of a sum')
        self.done.add(name)
        return ast.copy_location(expr, node)


class _Unit(ast.NodeTransformer):
    """Products with a parameter bound to 1.0 replaced by the other factor (exact in IEEE
    arithmetic: x * 1.0 is x for every x, infinities, NaN and -0.0 included)."""

    def __init__(self, names: frozenset[str]) -> None:
        self.names = names

    def visit_BinOp(self, node: ast.BinOp) -> ast.AST:
        self.generic_visit(node)
        if isinstance(node.op, ast.Mult):
            for one, other in ((node.left, node.right), (node.right, node.left)):
                if isinstance(one, ast.Name) and one.id in self.names:
                    return other
        return node


@functools.lru_cache(maxsize=None)
def _copy(fn: Callable[..., Any], n_values: int | None, drop: tuple[str, ...],
          inline: tuple[tuple[str, str | None], ...],
          constants: frozenset[str], unit: frozenset[str] = frozenset()
          ) -> tuple[Any, str, tuple[str, ...]]:
    """The copy's code (compiled once per kernel function and form: the values are its
    globals), its function's name and the names of its parameters."""
    lines, first = inspect.getsourcelines(fn)
    tree = ast.parse(textwrap.dedent(''.join(lines)))
    fdef = tree.body[0]
    if not isinstance(fdef, ast.FunctionDef) or not fdef.args.args:
        raise TypeError(f'bind: {fn.__qualname__} is not a function with parameters')
    fdef.decorator_list = []
    names: list[str] = []
    params = fdef.args.args[0].arg if n_values is not None else None
    if params is not None:
        body = fdef.body
        i = 1 if (isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant)
                  and isinstance(body[0].value.value, str)) else 0
        st = body[i] if i < len(body) else None
        if not (isinstance(st, ast.Assign) and len(st.targets) == 1
                and isinstance(st.targets[0], ast.Tuple) and isinstance(st.value, ast.Name)
                and st.value.id == params
                and all(isinstance(e, ast.Name) for e in st.targets[0].elts)):
            raise TypeError(f'bind: the first statement of {fn.__qualname__} must unpack '
                            f'{params}: "a, b, ... = {params}"')
        names = [e.id for e in st.targets[0].elts]        # type: ignore[attr-defined]
        if len(names) != n_values:
            raise TypeError(f'bind: {fn.__qualname__} unpacks {len(names)} parameters, '
                            f'{n_values} given')
        del body[i]
    gone = {params, *drop} - {None}
    fdef.args.args = [a for a in fdef.args.args if a.arg not in gone]
    if inline:
        tr = _Inline({k: None if v is None else ast.parse(v, mode='eval').body
                      for k, v in inline})
        tree = tr.visit(tree)
        missing = {k for k, _ in inline} - tr.done
        if missing:
            raise TypeError(f'bind: {fn.__qualname__} calls none of {sorted(missing)}')
    if set(drop) - constants:
        tree = _Drop(set(drop) - constants).visit(tree)
    if unit:
        tree = _Unit(unit).visit(tree)
    used = {n.id for n in ast.walk(tree) if isinstance(n, ast.Name)}
    left = (gone - {params} - set(constants)) & used
    if left:
        raise TypeError(f'bind: {fn.__qualname__} still uses {sorted(left)}')
    stored = {n.id for n in ast.walk(tree) if isinstance(n, ast.Name)
              and isinstance(n.ctx, ast.Store)} & set(names)
    if stored:          # the copy's constants would become locals, unbound where not assigned
        raise TypeError(f'bind: {fn.__qualname__} assigns its parameters {sorted(stored)}')
    clash = {n for n in names if n != '_' and n in fn.__globals__} & used
    if clash:
        raise TypeError(f'bind: the parameters {sorted(clash)} of {fn.__qualname__} are also '
                        'globals of its module')
    ast.fix_missing_locations(tree)
    ast.increment_lineno(tree, first - 1)
    return (compile(tree, inspect.getsourcefile(fn) or '<kernel>', 'exec'), fdef.name,
            tuple(names))


def bind(fn: Callable[..., Any], values: Sequence[Any] | None, *, drop: Sequence[str] = (),
         inline: Mapping[str, str | None] | None = None,
         namespace: Mapping[str, Any] | None = None,
         name: str | None = None, unit: Sequence[str] = ()) -> Callable[..., Any]:
    """The pure path's copy of the kernel function ``fn(params, *args)``: a function of
    ``args`` in which the names the first statement unpacks from ``params`` are constants
    (``values``, in order), compiled from ``fn``'s own source (its tracebacks name its lines).

    Args:
        fn: a kernel function whose first statement (after a docstring) is
            ``name1, name2, ... = params``.
        values: the parameters, as many as the names; None: ``fn`` has none to bind (its
            first argument stays).
        drop: further kernel-only arguments to remove, from the signature and from the calls
            that pass them on; nothing else may use them after ``inline``, unless
            ``namespace`` gives them (they are then constants of the copy).
        inline: calls of these functions replaced by an expression (source text over the
            function's own names; ``namespace`` gives the names it reads), or, for None,
            dropped from the sum they end.
        namespace: more constants of the copy (an inlined expression's).
        name: the copy's name (default: ``fn``'s).
        unit: parameters that are 1.0 and whose products drop out of the copy (a factor that
            is off: a plant's hysteresis); each must be 1.0.

    Raises:
        TypeError: ``fn`` is not of that form, ``values`` has another length, a constant's name
            is also a global ``fn`` reads or a name it assigns, or a dropped argument is still
            used, or a ``unit`` parameter is not 1.0.
    """
    code, fname, names = _copy(fn, None if values is None else len(values), tuple(drop),
                               tuple((inline or {}).items()), frozenset(namespace or ()),
                               frozenset(unit))
    bound = dict(zip(names, values or ()))
    for n in unit:
        if bound.get(n) != 1.0:
            raise TypeError(f'bind: {fn.__qualname__}: unit parameter {n} is '
                            f'{bound.get(n, "not a parameter")!r}, not 1.0')
    ns = dict(fn.__globals__)
    ns.update(namespace or {})
    ns.update((n, v) for n, v in zip(names, values or ()) if n != '_')
    exec(code, ns)
    out = ns[fname]
    out.__doc__ = fn.__doc__
    if name is not None:
        out.__name__ = out.__qualname__ = name
    out.kernel = fn                 # type: ignore[attr-defined]
    out.parameters = tuple(n for n in names if n not in unit)  # type: ignore[attr-defined]
    return out


def rebind(copy: Callable[..., Any], **values: Any) -> None:
    """New values of some of a :func:`bind` copy's parameters, from its next call on (a
    state the copy reads as a constant between steps: a muscle's hysteresis factors). A
    ``unit`` parameter is gone from the copy: it cannot be rebound."""
    unknown = set(values) - set(getattr(copy, 'parameters', ()))
    if unknown:
        raise TypeError(f'rebind: {sorted(unknown)} are not parameters of {copy.__name__}')
    copy.__globals__.update(values)
