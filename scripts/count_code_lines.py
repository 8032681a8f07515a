"""Count code lines of Python packages: lines holding a token that is not a comment, a
docstring or layout (blank lines, NEWLINE/NL/INDENT/DEDENT). Usage:

    python scripts/count_code_lines.py [PACKAGE_DIR ...]     (default: offboard plant_sitl offline_sim)
"""

from __future__ import annotations

import ast
import io
import sys
import tokenize
from pathlib import Path

_LAYOUT = {tokenize.NEWLINE, tokenize.NL, tokenize.INDENT, tokenize.DEDENT, tokenize.COMMENT,
           tokenize.ENCODING, tokenize.ENDMARKER}


def _docstring_lines(tree: ast.AST) -> set[int]:
    lines: set[int] = set()
    for node in ast.walk(tree):
        if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)):
            body = node.body
            if body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant) \
                    and isinstance(body[0].value.value, str):
                lines.update(range(body[0].lineno, body[0].end_lineno + 1))
    return lines


def code_lines(source: str) -> int:
    """Lines with code in ``source`` (comments, docstrings and blank lines not counted)."""
    doc = _docstring_lines(ast.parse(source))
    lines: set[int] = set()
    for tok in tokenize.generate_tokens(io.StringIO(source).readline):
        if tok.type in _LAYOUT:
            continue
        for ln in range(tok.start[0], tok.end[0] + 1):
            if ln not in doc:
                lines.add(ln)
    return len(lines)


def main(argv: list[str]) -> int:
    dirs = argv or ["offboard", "plant_sitl", "offline_sim"]
    total_code = total_lines = 0
    for d in dirs:
        p = Path(d)
        if not p.is_dir():
            continue
        code = lines = 0
        for f in sorted(p.rglob("*.py")):
            src = f.read_text()
            code += code_lines(src)
            lines += len(src.splitlines())
        print(f"{d:12s} {lines:6d} lines {code:6d} code lines")
        total_code += code
        total_lines += lines
    print(f"{'total':12s} {total_lines:6d} lines {total_code:6d} code lines")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
