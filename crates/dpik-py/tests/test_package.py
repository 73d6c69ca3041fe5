"""The package as installed: the stub describes what the module has, the
example runs as a new user would run it."""

import ast
import pathlib
import subprocess
import sys

import dpik

PACKAGE = pathlib.Path(dpik.__file__).parent
REPO = pathlib.Path(__file__).resolve().parents[3]


def stub():
    tree = ast.parse((PACKAGE / "__init__.pyi").read_text())
    names, classes = set(), {}
    for node in tree.body:
        if isinstance(node, ast.ClassDef):
            names.add(node.name)
            classes[node.name] = {n.name for n in node.body if isinstance(n, (ast.FunctionDef,))}
        elif isinstance(node, ast.FunctionDef):
            names.add(node.name)
        elif isinstance(node, ast.AnnAssign):
            names.add(node.target.id)
        elif isinstance(node, ast.Assign):
            names.update(t.id for t in node.targets)
        elif isinstance(node, ast.ImportFrom):
            names.update(a.asname or a.name for a in node.names)
    return names, classes


def test_the_stub_and_py_typed_ship_with_the_package():
    assert (PACKAGE / "py.typed").exists()
    names, classes = stub()
    missing = [n for n in dpik.__all__ if n not in names]
    assert not missing, f"in dpik.__all__ but not in __init__.pyi: {missing}"
    for cls in ["Robot", "Task", "Runtime"]:
        public = {n for n in dir(getattr(dpik, cls)) if not n.startswith("_")}
        assert public <= classes[cls], f"{cls}: not in the stub: {public - classes[cls]}"
        assert classes[cls] - {"__init__", "__enter__", "__exit__"} <= public | {"__init__"}, (
            f"{cls}: in the stub but not in the module: {classes[cls] - public}"
        )


def test_everything_public_has_a_docstring():
    for name in ["Robot", "Task", "Runtime", "solve_velocity", "solve_velocity_reference"]:
        obj = getattr(dpik, name)
        assert obj.__doc__ and len(obj.__doc__) > 40, name
    for cls in [dpik.Robot, dpik.Task, dpik.Runtime]:
        for n in dir(cls):
            if not n.startswith("_"):
                assert getattr(cls, n).__doc__, f"{cls.__name__}.{n} has no docstring"


def test_the_example_runs_as_is():
    out = subprocess.run(
        [sys.executable, str(REPO / "examples/python/reach.py")], capture_output=True, text=True, timeout=300
    )
    assert out.returncode == 0, out.stdout + out.stderr
    assert "converged=True" in out.stdout
    assert "max |DP − centralized|" in out.stdout


def test_the_readme_python_example_runs_as_written(tmp_path):
    from conftest import urdf

    readme = (REPO / "README.md").read_text()
    block = readme.split("### From Python")[1].split("```python\n")[1].split("```")[0]
    assert "dpik.Robot.from_urdf(\"panda.urdf\")" in block
    code = block.replace("\"panda.urdf\"", repr(urdf("panda")))
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stdout + out.stderr
    assert "'converged': True" in out.stdout
