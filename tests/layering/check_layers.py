#!/usr/bin/env python3
"""Includes point only downward: a file of layer X (include/fusiondepth/X/, src/X/) includes
fusiondepth/Y/... only for Y at or below X in the order below, and no public header includes a
private one (src/). And no source file (library, program, tests, benchmarks, examples) is longer
than MAX_LINES. Prints each violation with its file and line; exit 1 if any.
   check_layers.py SOURCE_DIR"""
import pathlib
import re
import sys

LAYERS = ["core", "geometry", "io", "data", "nets", "losses", "fusion", "train", "eval", "config", "api"]
RANK = {name: i for i, name in enumerate(LAYERS)}
MAX_LINES = 800
INCLUDE = re.compile(r'^\s*#\s*include\s+"([^"]+)"')


def main(root: pathlib.Path) -> int:
    problems = []
    files = 0
    for base in ("include/fusiondepth", "src"):
        for path in sorted((root / base).rglob("*")):
            if path.suffix not in (".h", ".cpp") or not path.is_file():
                continue
            layer = path.relative_to(root / base).parts[0]
            if layer not in RANK:
                problems.append(f"{path.relative_to(root)}: in no layer (expected one of {', '.join(LAYERS)})")
                continue
            files += 1
            for n, line in enumerate(path.read_text().splitlines(), 1):
                m = INCLUDE.match(line)
                if not m:
                    continue
                target = m.group(1)
                where = f"{path.relative_to(root)}:{n}"
                if target.startswith("fusiondepth/"):
                    to = target.split("/")[1]
                    if to not in RANK:
                        problems.append(f"{where}: includes {target}, in no layer")
                    elif RANK[to] > RANK[layer]:
                        problems.append(f"{where}: layer {layer} includes {target} of the higher layer {to}")
                elif base == "include/fusiondepth":
                    problems.append(f"{where}: public header includes the private {target}")
                else:  # a private header, relative to the including file
                    resolved = (path.parent / target).resolve()
                    try:
                        to = resolved.relative_to((root / "src").resolve()).parts[0]
                    except ValueError:
                        problems.append(f"{where}: includes {target} outside src/")
                        continue
                    if to != layer:
                        problems.append(f"{where}: includes {target}, private to layer {to}")
    for base in ("include", "src", "apps", "tests", "bench", "examples", "fuzz"):
        for path in sorted((root / base).rglob("*")):
            if path.suffix in (".h", ".cpp") and path.is_file():
                lines = len(path.read_text().splitlines())
                if lines > MAX_LINES:
                    problems.append(f"{path.relative_to(root)}: {lines} lines (at most {MAX_LINES}: split it)")
    for p in problems:
        print(p)
    print(f"check_layers: {files} files, {len(problems)} problem(s)")
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main(pathlib.Path(sys.argv[1] if len(sys.argv) > 1 else ".")))
