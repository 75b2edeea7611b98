"""The package's habits, checked: short functions, justified lint exceptions, and nothing that
runs a script, loads a file by path or edits sys.path (an installed wheel has no scripts)."""

from __future__ import annotations

import ast
import re
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "python" / "nop"
MAX_BODY_LINES = 80
JUSTIFIED = re.compile(r"#\s*noqa:\s*[A-Z0-9, ]+\s+—\s+\S")


def _sources() -> list[Path]:
    files = sorted(PACKAGE.rglob("*.py"))
    assert len(files) > 30, files  # the walk found the package
    return files


def _signature_comments(lines: list[str], fn: ast.FunctionDef | ast.AsyncFunctionDef) -> str:
    """The text of a function's `def` line(s), up to its first statement."""
    return "".join(lines[fn.lineno - 1 : fn.body[0].lineno - 1])


def test_no_function_body_over_80_lines_without_a_justified_exception():
    """A body over 80 lines (its docstring not counted) carries `# noqa: PLR0915 — why` on its def."""
    long = []
    for path in _sources():
        lines = path.read_text().splitlines(keepends=True)
        for fn in ast.walk(ast.parse("".join(lines))):
            if not isinstance(fn, (ast.FunctionDef, ast.AsyncFunctionDef)):
                continue
            body = fn.body
            if len(body) > 1 and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant):
                body = body[1:]
            size = fn.end_lineno - body[0].lineno + 1
            signature = _signature_comments(lines, fn)
            if size > MAX_BODY_LINES and not ("PLR0915" in signature and JUSTIFIED.search(signature)):
                long.append(f"{path.relative_to(PACKAGE)}:{fn.lineno} {fn.name} ({size} lines)")
    assert not long, long


def test_every_complexity_exception_says_why():
    """`# noqa: PLR0913/PLR0915/C901` always with `— reason`."""
    bare = []
    for path in _sources():
        for i, line in enumerate(path.read_text().splitlines(), 1):
            if re.search(r"noqa:[^#]*\b(PLR0913|PLR0915|C901)\b", line) and not JUSTIFIED.search(line):
                bare.append(f"{path.relative_to(PACKAGE)}:{i}: {line.strip()}")
    assert not bare, bare


def _offences(source: str, name: str) -> list[str]:
    found = []
    for node in ast.walk(ast.parse(source)):
        text = ast.unparse(node) if isinstance(node, (ast.Call, ast.Attribute)) else ""
        if isinstance(node, ast.Attribute) and node.attr == "spec_from_file_location":
            found.append(f"{name}: {text}")
        if isinstance(node, ast.Attribute) and text in ("sys.path.insert", "sys.path.append", "sys.path.extend"):
            found.append(f"{name}: {text}")
        if isinstance(node, ast.Call) and text.startswith(("subprocess.", "os.system", "os.exec")):
            # The external programs the package runs: git for provenance (nop.machine), and the
            # C++ compiler and the compiled Pinocchio bench of `nop bench`'s live reference, and
            # pkg-config, the C compiler and the compiled C caller of its C ABI row.
            allowed = (name == "machine.py" and text.startswith("subprocess.run(['git'")) or name in ("pinocchio_ref.py", "c_abi_ref.py")
            if not allowed:
                found.append(f"{name}: {text[:80]}")
    return found


def test_the_package_runs_no_script_loads_no_file_by_path_and_leaves_sys_path_alone():
    # What the check finds: the three ways training was run before nop.train.
    before = (
        "subprocess.run([sys.executable, 'training/train_fno.py'])\n"
        "spec = importlib.util.spec_from_file_location('t', 'training/train_fno.py')\n"
        "sys.path.insert(0, 'training')\n"
    )
    assert len(_offences(before, "mismatch.py")) == 3
    found = [f for path in _sources() for f in _offences(path.read_text(), path.name)]
    assert not found, found
