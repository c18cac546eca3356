"""Write the model-data C file of a native FMU from a verified affine model.

The file defines one ``const avis_model_data AVIS_MODEL`` (fmu_src/native/avis_model.h):
sizes, structure, the nominal descriptor X0 (dense, every number written exactly with
17 significant digits), the sensitivities of the settable parameters (sparse), the
variables and the parameter rules. It holds data only; every rule is in the runtime.
"""

from __future__ import annotations

import math
from typing import Iterable, Sequence

import numpy as np

from .affine import AffineModel

__all__ = ["model_data_source", "c_string"]

_RULE = {"finite": "AVIS_RULE_FINITE", "positive": "AVIS_RULE_POSITIVE",
         "non-negative": "AVIS_RULE_NON_NEGATIVE"}
_CAUSALITY = {"input": "AVIS_INPUT", "output": "AVIS_OUTPUT", "parameter": "AVIS_PARAMETER",
              "structural": "AVIS_STRUCTURAL"}


def c_string(text: str) -> str:
    """A C string literal (ASCII; anything else escaped as UTF-8 octets)."""
    out = ['"']
    for byte in text.encode("utf-8"):
        ch = chr(byte)
        if ch in '"\\':
            out.append("\\" + ch)
        elif 32 <= byte < 127:
            out.append(ch)
        else:
            out.append(f"\\{byte:03o}")
    out.append('"')
    return "".join(out)


def _double(x: float) -> str:
    x = float(x)
    if math.isnan(x):
        return "NAN"
    if math.isinf(x):
        return "INFINITY" if x > 0 else "-INFINITY"
    return repr(x) if "e" in repr(x) or "." in repr(x) else repr(x) + ".0"


def _array(ctype: str, name: str, values: Sequence, fmt, per_line: int = 6) -> tuple[str, str]:
    """(definition, expression for the struct): NULL for an empty array."""
    values = list(values)
    if not values:
        return "", "NULL"
    body = []
    for i in range(0, len(values), per_line):
        body.append("    " + ", ".join(fmt(v) for v in values[i:i + per_line]) + ",")
    return f"static const {ctype} {name}[{len(values)}] = {{\n" + "\n".join(body) + "\n};\n", name


def _sparse(prefix: str, columns: Iterable[np.ndarray | None]) -> tuple[str, str]:
    """CSR of the sensitivity columns (None: a structural parameter, no entries)."""
    start, index, value = [0], [], []
    for col in columns:
        if col is not None:
            nz = np.flatnonzero(col)
            index += nz.tolist()
            value += col[nz].tolist()
        start.append(len(index))
    parts = [_array("int", f"{prefix}_START", start, str, 12),
             _array("int", f"{prefix}_INDEX", index, str, 12),
             _array("double", f"{prefix}_VALUE", value, _double)]
    text = "".join(p[0] for p in parts)
    return text, "{" + ", ".join(p[1] for p in parts) + "}"


def model_data_source(model: AffineModel, token: str) -> str:
    """The C text of the model-data file for ``model`` with the FMI token ``token``."""
    spec, d = model.spec, model.nominal
    sizes = d.sizes
    params = spec.parameters
    variables = list(spec.variables)
    n_desc = model.n_descriptor
    defs: list[str] = []
    fields: dict[str, str] = {}

    def add(key: str, ctype: str, name: str, values, fmt, per_line=6):
        text, expr = _array(ctype, name, values, fmt, per_line)
        defs.append(text)
        fields[key] = expr

    add("contact_dims", "int", "CONTACT_DIMS", d.contact_dims, str, 12)
    add("delayed", "int", "DELAYED", d.delayed_inputs, str, 12)
    add("ramp_position", "int", "RAMP_POSITION", [r[0] for r in d.ramps], str, 12)
    add("ramp_rate", "int", "RAMP_RATE", [r[1] for r in d.ramps], str, 12)
    add("field_offset", "int", "FIELD_OFFSET", model.offsets, str, 12)
    add("numeric", "double", "NUMERIC", model.vector0[:n_desc], _double, 4)
    add("names", "char *const", "NAMES", [v.name for v in variables], c_string, 4)
    add("start", "double", "START", [v.start if v.causality == "parameter" else 0.0
                                     for v in variables], _double, 4)
    causality = ["structural" if v.name in model.structural else v.causality for v in variables]
    add("causality", "signed char", "CAUSALITY", [_CAUSALITY[c] for c in causality], str, 4)
    add("rule", "signed char", "RULE", [_RULE[v.rule] for v in params], str, 4)
    add("lower", "double", "LOWER", [v.bounds[0] if v.bounds else -math.inf for v in params],
        _double, 4)
    add("upper", "double", "UPPER", [v.bounds[1] if v.bounds else math.inf for v in params],
        _double, 4)
    add("off_value", "double", "OFF_VALUE",
        [math.nan if v.off_value is None else v.off_value for v in params], _double, 4)
    add("value_problem", "char *const", "VALUE_PROBLEM",
        [model.off_problems.get(v.name) for v in params],
        lambda s: "NULL" if s is None else c_string(s), 1)
    names_alg = list(d.algebraic_names) or [f"a[{i}]" for i in range(sizes["m"])]
    names_alg += [f"a[{i}]" for i in range(len(names_alg), sizes["m"])]
    add("algebraic_names", "char *const", "ALGEBRAIC_NAMES", names_alg, c_string, 4)

    text, sens_expr = _sparse("SENS", [model.sensitivities[v.name][:n_desc]
                                       if v.name in model.sensitivities else None
                                       for v in params])
    defs.append(text)
    checks = []
    for c, check in enumerate(spec.checks):
        a, b = model.check_offsets[c], model.check_offsets[c + 1]
        dim = int(round(math.sqrt(b - a)))
        nominal_text, nominal_expr = _array("double", f"CHECK{c}_NOMINAL", model.vector0[a:b],
                                            _double, 4)
        defs.append(nominal_text)
        text, expr = _sparse(f"CHECK{c}", [model.sensitivities[v.name][a:b]
                                           if v.name in model.sensitivities else None
                                           for v in params])
        defs.append(text)
        checks.append(f"    {{{dim}, {nominal_expr}, {expr}, {c_string(check.message)}}},")
    if checks:
        defs.append("static const avis_check CHECKS[] = {\n" + "\n".join(checks) + "\n};\n")

    header = (f"/* Model data of the avis native FMU {spec.model_identifier}: generated by\n"
              " * avis.build_scripts.native from the physics core; do not edit.\n"
              f" * settable parameters: {', '.join(model.settable) or 'none'}\n"
              f" * structural parameters: {', '.join(model.structural) or 'none'} */\n"
              '#include <math.h>\n#include <stddef.h>\n\n#include "avis_model.h"\n\n')
    struct = f"""const avis_model_data AVIS_MODEL = {{
    {c_string(spec.model_identifier)},
    {c_string(token)},
    {sizes['n']}, {sizes['m']}, {sizes['p']}, {sizes['q']}, {sizes['k']},
    {len(d.contact_dims)}, {fields['contact_dims']},
    {len(d.delayed_inputs)}, {fields['delayed']},
    {len(d.ramps)}, {fields['ramp_position']}, {fields['ramp_rate']},
    {n_desc}, {fields['field_offset']}, {fields['numeric']},
    {len(variables)}, {fields['names']}, {fields['start']}, {fields['causality']},
    {len(params)}, {fields['rule']}, {fields['lower']}, {fields['upper']},
    {fields['off_value']}, {fields['value_problem']},
    {sens_expr},
    {fields['algebraic_names']},
    {len(checks)}, {'CHECKS' if checks else 'NULL'},
}};
"""
    return header + "\n".join(t for t in defs if t) + "\n" + struct
