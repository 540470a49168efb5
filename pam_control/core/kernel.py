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
import inspect
import textwrap
from collections.abc import Callable, Mapping, Sequence
from typing import Any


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


def bind(fn: Callable[..., Any], values: Sequence[Any], *, drop: Sequence[str] = (),
         inline: Mapping[str, str | None] | None = None,
         namespace: Mapping[str, Any] | None = None) -> Callable[..., Any]:
    """The pure path's copy of the kernel function ``fn(params, *args)``: a function of
    ``args`` in which the names the first statement unpacks from ``params`` are constants
    (``values``, in order), compiled from ``fn``'s own source (its tracebacks name its lines).

    Args:
        fn: a kernel function whose first statement (after a docstring) is
            ``name1, name2, ... = params``.
        values: the parameters, as many as the names.
        drop: further kernel-only arguments to remove; nothing may use them after ``inline``.
        inline: calls of these functions replaced by an expression (source text over the
            function's own names; ``namespace`` gives the names it reads), or, for None,
            dropped from the sum they end.
        namespace: more constants of the copy (an inlined expression's).

    Raises:
        TypeError: ``fn`` is not of that form, ``values`` has another length, a constant's name
            is also a global ``fn`` reads, or a dropped argument is still used.
    """
    lines, first = inspect.getsourcelines(fn)
    tree = ast.parse(textwrap.dedent(''.join(lines)))
    fdef = tree.body[0]
    if not isinstance(fdef, ast.FunctionDef) or not fdef.args.args:
        raise TypeError(f'bind: {fn.__qualname__} is not a function with parameters')
    fdef.decorator_list = []
    params = fdef.args.args[0].arg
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
    if len(names) != len(values):
        raise TypeError(f'bind: {fn.__qualname__} unpacks {len(names)} parameters, '
                        f'{len(values)} given')
    del body[i]
    gone = {params, *drop}
    fdef.args.args = [a for a in fdef.args.args if a.arg not in gone]
    if inline:
        tr = _Inline({k: None if v is None else ast.parse(v, mode='eval').body
                      for k, v in inline.items()})
        tree = tr.visit(tree)
        missing = set(inline) - tr.done
        if missing:
            raise TypeError(f'bind: {fn.__qualname__} calls none of {sorted(missing)}')
    used = {n.id for n in ast.walk(tree) if isinstance(n, ast.Name)}
    left = (gone - {params}) & used
    if left:
        raise TypeError(f'bind: {fn.__qualname__} still uses {sorted(left)}')
    consts = {n: v for n, v in zip(names, values) if n != '_'}
    clash = {n for n in consts if n in fn.__globals__} & used
    if clash:
        raise TypeError(f'bind: the parameters {sorted(clash)} of {fn.__qualname__} are also '
                        'globals of its module')
    ast.fix_missing_locations(tree)
    ast.increment_lineno(tree, first - 1)
    ns = dict(fn.__globals__)
    ns.update(namespace or {})
    ns.update(consts)
    exec(compile(tree, inspect.getsourcefile(fn) or '<kernel>', 'exec'), ns)
    out = ns[fdef.name]
    out.__doc__ = fn.__doc__
    out.kernel = fn                 # type: ignore[attr-defined]
    return out
