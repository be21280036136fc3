"""Group the survivors of a mutmut run (benchmarks/mutmut_run.sh) by what the mutation does.

Reads OUT/survivor-diffs.txt (one ``== NAME`` line per surviving mutant, then its ``-``
and ``+`` lines) and sorts every survivor into one kind, by the shape of its diff:

* ``message``: the text of an exception's message (or of a log call or an f-string
  message) changed or dropped;
* ``dtype``: a dtype argument dropped or set to None (``astype(None)``, ``dtype=None``,
  ``.to(None)``, ``np.asarray(x, )``);
* ``zero_grad``: ``set_to_none=`` changed (the gradients are zero either way);
* ``default``: a parameter's default value changed (``def`` line);
* ``string``: any other string constant changed (dictionary keys, names, modes);
* ``other``: the rest, which needs reading.

It prints the count by module, function and kind, then every ``other`` survivor's diff.

    .venv/bin/python benchmarks/mutmut_groups.py OUT/survivor-diffs.txt
"""

from __future__ import annotations

import re
import sys
from collections import Counter, defaultdict

_STR = re.compile(r"(\"[^\"]*\"|'[^']*')")
_DTYPE = re.compile(r"(astype\(None\)|dtype=None|\.to\(None\)|asarray\([^,()]+, *\)|, \)$)")


def kind(minus: list[str], plus: list[str]) -> str:
    a, b = " ".join(minus), " ".join(plus)
    if "set_to_none" in a and "set_to_none" in b:
        return "zero_grad"
    if a.lstrip("- ").startswith("def ") or re.search(r"^\s*-?\s*\w+: [\w\[\], |.]+ = ", a):
        if _STR.sub("", a.replace("-", "", 1)) != _STR.sub("", b.replace("+", "", 1)):
            return "default" if "=" in a else "other"
        return "default"
    if "raise " in a and "raise " in b:
        return "message"
    if _DTYPE.search(b) and not _DTYPE.search(a):
        return "dtype"
    if _STR.sub("S", a[1:]) == _STR.sub("S", b[1:]) and a != b:
        messagey = ("raise " in a) or ("Error(" in a) or ("log." in a) or ("warn" in a)
        return "message" if messagey or 'f"' in a else "string"
    return "other"


def read(path: str) -> list[tuple[str, list[str], list[str]]]:
    out: list[tuple[str, list[str], list[str]]] = []
    for line in open(path, encoding="utf-8"):
        line = line.rstrip("\n")
        if line.startswith("== "):
            out.append((line[3:], [], []))
        elif out and line.startswith("- "):
            out[-1][1].append(line)
        elif out and line.startswith("+ "):
            out[-1][2].append(line)
    return out


def where(name: str) -> tuple[str, str]:
    """(module, function) of a mutant name like pkg.mod.xǁClassǁmethod__mutmut_3."""
    base = name.split("__mutmut_")[0]
    module, _, func = base.rpartition(".")
    return module.removeprefix("pepcrl_tools."), func.lstrip("x").replace("ǁ", ".").strip(".")


def main() -> None:
    survivors = read(sys.argv[1])
    by: Counter[tuple[str, str, str]] = Counter()
    others: dict[str, list[tuple[str, list[str], list[str]]]] = defaultdict(list)
    for name, minus, plus in survivors:
        k = kind(minus, plus)
        module, func = where(name)
        by[(module, func, k)] += 1
        if k == "other":
            others[f"{module}.{func}"].append((name, minus, plus))
    kinds = Counter(k for (_, _, k), n in by.items() for _ in range(n))
    print(f"{len(survivors)} survivors: " + ", ".join(f"{k} {n}" for k, n in kinds.most_common()))
    modules: Counter[str] = Counter()
    for (module, _, _), n in by.items():
        modules[module] += n
    for module, n in modules.most_common():
        parts = Counter()
        for (m, _, k), c in by.items():
            if m == module:
                parts[k] += c
        print(f"  {module}: {n} ({', '.join(f'{k} {c}' for k, c in parts.most_common())})")
    print("\nsurvivors of kind 'other', by function:")
    for func, items in sorted(others.items(), key=lambda kv: -len(kv[1])):
        print(f"\n### {func} ({len(items)})")
        for name, minus, plus in items:
            print(f"  {name.split('__mutmut_')[1]}: " + " | ".join(m[2:].strip() for m in minus)
                  + "  ->  " + " | ".join(p[2:].strip() for p in plus))


if __name__ == "__main__":
    main()
