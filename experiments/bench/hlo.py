"""What the compiled step body holds: kernels XLA launches per sample and transcendental
operations per scenario and sample, read from the HLO text of an executable."""

from __future__ import annotations

import collections
import math
import re

TRANSCENDENTAL = ("cosine", "sine", "exponential", "exponential-minus-one", "log", "tanh")
TRANSCENDENTAL += ("sqrt", "rsqrt", "power", "atan2")
KERNELS = ("fusion", "dot", "copy", "custom-call", "dynamic-update-slice", "dynamic-slice")


# the compiled step body (HLO text of a row's executable)
_HEADER = re.compile(r"^(?:ENTRY )?%?([\w.\-]+) \(.*\) -> .* \{$")
_OPCODE = re.compile(r"\s([a-z][a-z0-9\-]*)\(")
_ARRAY = re.compile(r"^(pred|[suf]\d+|bf16)\[([\d,]*)\]")
_WORD = {"pred": 1, "bf16": 2}


def _computations(text: str) -> dict[str, list[str]]:
    comps: dict[str, list[str]] = {}
    current = None
    for line in text.splitlines():
        header = _HEADER.match(line)
        if header:
            current = header.group(1)
            comps[current] = []
        elif line.startswith("}"):
            current = None
        elif current is not None and " = " in line:
            comps[current].append(line.strip())
    return comps


def _opcode(line: str) -> str:
    match = _OPCODE.search(" " + line.split(" = ", 1)[1])
    return match.group(1) if match else "?"


def _result_bytes(line: str) -> int:
    match = _ARRAY.match(line.split(" = ", 1)[1])
    if match is None:
        return 0
    kind, dims = match.groups()
    word = _WORD.get(kind, int(kind[1:]) // 8 if kind[1:].isdigit() else 8)
    return word * math.prod(int(d) for d in dims.split(",") if d)


def step_body_stats(text: str) -> dict:
    """What XLA runs per sample: the innermost ``while`` body of the executable's HLO.

    kernels: its fusions, dots, copies, dynamic slices and custom calls (each one launched
    per step); transcendentals: cos, sin, exp, log, tanh, sqrt, power, ... ops in it and the
    computations it calls (each on the whole batch); copy_bytes: bytes its copies write.
    """
    comps = _computations(text)
    bodies = {}
    for lines in comps.values():
        for line in lines:
            if _opcode(line) == "while":
                match = re.search(r"body=%?([\w.\-]+)", line)
                if match and match.group(1) in comps:
                    bodies[match.group(1)] = comps[match.group(1)]
    inner = [b for b, lines in bodies.items() if not any(_opcode(x) == "while" for x in lines)]
    if not inner:
        return {}
    body = max(inner, key=lambda b: len(comps[b]))
    counts: collections.Counter = collections.Counter()

    def visit(name: str, seen: tuple = ()) -> None:
        for line in comps.get(name, ()):
            counts[_opcode(line)] += 1
            for callee in re.findall(r"(?:calls|to_apply)=%?([\w.\-]+)", line):
                if callee not in seen:
                    visit(callee, (*seen, callee))

    visit(body)
    top = [_opcode(line) for line in comps[body]]
    copies = sum(_result_bytes(line) for line in comps[body] if _opcode(line) == "copy")
    return {
        "kernels": sum(op in KERNELS for op in top),
        "fusions": top.count("fusion"),
        "dots": counts["dot"],
        "copy_bytes": copies,
        "transcendentals": sum(counts[op] for op in TRANSCENDENTAL),
        "divides": counts["divide"],
        "multiply_add": counts["multiply"] + counts["add"] + counts["subtract"],
        "ops": {op: counts[op] for op in TRANSCENDENTAL if counts[op]},
    }
