"""One MOSAIC tick for one trial in plain Python floats: what the responsibility mixer runs every dt.

:func:`scalar_tick` returns a function specialized to the sizes (n modules, nx states, nu inputs): its
body is straight-line code, one statement per quantity, generated once at construction (as
``dataclasses`` and ``namedtuple`` generate theirs), so a tick does no loop, slice or temporary list.
The equations, in the order the function computes them:

* e_i = Σ_j r_ij² (Eq. 2 on the residuals r_i = ẋ̂_i − ẋ the module systems output);
* E_i = a·E_i + (1 − a)·e_i with a = exp(−dt/ε) (Eq. 7 exactly discretized; a = 0: E = e);
* without a prior, z_i = (min_j E_j − E_i)·c with c = 1/2σ²; with log λ̂,
  z_i = log λ̂_i − (E_i − min_{j allowed} E_j)·c, then shifted by max_j z_j (Eq. 4 in the log domain;
  log λ̂_j = −inf excludes module j);
* λ_i = exp(z_i) / Σ_j exp(z_j), summed left to right;
* u_k = Σ_i λ_i·u_ik (Eq. 18), clipped to ±limit when the limit is finite.

:func:`responsibility` in :mod:`mosaic_drake.core.responsibility` is the same softmax in numpy, the
reference the tests compare this with; :func:`tick_source` shows the generated code.
"""

from __future__ import annotations

import math
from collections.abc import Callable

from .errors import check_int


def _sum(terms) -> str:
    return " + ".join(terms)


def _extreme(name: str, terms: list) -> str:
    return f"{name}({', '.join(terms)})" if len(terms) > 1 else terms[0]


def tick_source(num_modules: int, num_states: int, num_inputs: int = 1, *, with_prior: bool = False) -> str:
    """The Python source of :func:`scalar_tick`'s function for these sizes.

    The function is ``tick(v, E, a, c, limit[, p])``: ``v`` the modules' [r_i; u_i] stacked (a list of
    n·(nx + nu) floats), ``E`` the previous averaged errors (read only when a != 0), ``a`` Eq. 7's decay,
    ``c`` = 1/2σ², ``limit`` the torque limit (inf: none), ``p`` the checked log λ̂. It returns
    ``(u, lam, E, finite)``; when ``finite`` is False, ``u`` is unclipped, for the error message.
    """
    n = check_int("num_modules", num_modules, minimum=1)
    nx = check_int("num_states", num_states, minimum=1)
    nu = check_int("num_inputs", num_inputs, minimum=1)
    w = nx + nu
    e = [f"e{i}" for i in range(n)]
    lines = [f"def tick(v, E, a, c, limit{', p' if with_prior else ''}):"]
    lines += [f"    e{i} = " + _sum(f"v[{i * w + j}] * v[{i * w + j}]" for j in range(nx)) for i in range(n)]
    lines += ["    if a != 0.0:", "        b = 1.0 - a"]
    lines += [f"        e{i} = a * E[{i}] + b * e{i}" for i in range(n)]
    if with_prior:
        pairs = ", ".join(f"(e{i}, p[{i}])" for i in range(n))
        lines.append(f"    best = min([x for x, q in ({pairs},) if q != NEG_INF])")
        lines += [f"    z{i} = p[{i}] - (e{i} - best) * c" for i in range(n)]
        lines.append("    top = " + _extreme("max", [f"z{i}" for i in range(n)]))
        lines += [f"    w{i} = exp(z{i} - top)" for i in range(n)]
    else:
        lines.append("    best = " + _extreme("min", e))
        lines += [f"    w{i} = exp((best - e{i}) * c)" for i in range(n)]
    lines.append("    total = " + _sum(f"w{i}" for i in range(n)))
    lines += [f"    l{i} = w{i} / total" for i in range(n)]
    lines += [f"    u{k} = " + _sum(f"l{i} * v[{i * w + nx + k}]" for i in range(n)) for k in range(nu)]
    u = [f"u{k}" for k in range(nu)]
    lines.append(f"    finite = isfinite(total + ({_sum(e)}) + ({_sum(u)}))")
    lines += ["    if finite and limit != INF:"]
    lines += [f"        u{k} = min(max(u{k}, -limit), limit)" for k in range(nu)]
    lines.append(f"    return [{', '.join(u)}], [{', '.join(f'l{i}' for i in range(n))}], [{', '.join(e)}], finite")
    return "\n".join(lines) + "\n"


def scalar_tick(num_modules: int, num_states: int, num_inputs: int = 1, *, with_prior: bool = False) -> Callable:
    """The tick of the module docstring for these sizes, as a function of plain floats (see
    :func:`tick_source` for its arguments and results)."""
    namespace = {"exp": math.exp, "isfinite": math.isfinite, "INF": math.inf, "NEG_INF": -math.inf}
    source = tick_source(num_modules, num_states, num_inputs, with_prior=with_prior)
    exec(compile(source, f"<mosaic tick n={num_modules} nx={num_states} nu={num_inputs}>", "exec"), namespace)
    return namespace["tick"]
