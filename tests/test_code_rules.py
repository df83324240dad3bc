"""Rules of the code that a reviewer would otherwise have to check by eye: no joint, body or cut
name of the model file written in src/ or tools/ (the robot's topology comes from the model
file), compiled kernels with at most 12 positional parameters (data passed by name), and the
physics and control packages importable without rclpy."""
import ast
import glob
import os
import subprocess
import sys

import pytest

import sprbm_sim as ss
from sprbm_sim.topology import BUS

TOP = os.path.join(os.path.dirname(__file__), "..")
SOURCES = sorted(glob.glob(os.path.join(TOP, "src", "**", "*.py"), recursive=True) +
                 glob.glob(os.path.join(TOP, "tools", "*.py")))


def _string_constants(path):
    """(line, text) of every string constant of a file that is not a docstring."""
    tree = ast.parse(open(path).read())
    docs = set()
    for node in ast.walk(tree):
        body = getattr(node, "body", None)
        if isinstance(node, (ast.Module, ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)) and body and \
                isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant):
            docs.add(id(body[0].value))
    return [(n.lineno, n.value) for n in ast.walk(tree)
            if isinstance(n, ast.Constant) and isinstance(n.value, str) and id(n) not in docs]


def _model_names(model):
    """Every name the model file gives a body, a joint, a cut joint or a motor (the topology's
    role label BUS, "bus", is the code's own name for the root subsystem)."""
    names = set(model.body_names) | set(model.joint_names) | set(model.cut_names) | set(model.motors)
    return names - {BUS}


def test_no_joint_name_is_written_in_src_or_tools():
    names = _model_names(ss.load_model())
    found = [f"{os.path.relpath(p, TOP)}:{line}: {text!r}" for p in SOURCES for line, text in _string_constants(p)
             if text in names]
    assert not found, "joint names written in code (read them from the model): " + "; ".join(found)


def test_the_name_check_finds_a_name(tmp_path):
    """The check above can fail: a file with a cut joint's name in it is found."""
    bad = tmp_path / "bad.py"
    bad.write_text('"""C1 in a docstring is fine."""\nMOTOR = "C1"\n')
    names = _model_names(ss.load_model())
    assert [t for _, t in _string_constants(str(bad)) if t in names] == ["C1"]


# the tests of compiled kernels: none is compiled with NUMBA_DISABLE_JIT=1
needs_jit = pytest.mark.skipif(os.environ.get("NUMBA_DISABLE_JIT", "0") not in ("", "0"), reason="numba is disabled")


def _is_kernel(fn):
    return any("njit" in ast.unparse(d) for d in fn.decorator_list)


def test_compiled_kernels_take_at_most_12_positional_parameters():
    wide = []
    for path in SOURCES:
        for node in ast.walk(ast.parse(open(path).read())):
            if isinstance(node, ast.FunctionDef) and _is_kernel(node) \
                    and len(node.args.args) > 12:
                wide.append(f"{os.path.relpath(path, TOP)}: {node.name} ({len(node.args.args)})")
    assert not wide, "kernels with more than 12 positional parameters: " + "; ".join(wide)


TESTS = sorted(glob.glob(os.path.join(TOP, "tests", "**", "*.py"), recursive=True))


def _python_calls_of_inner_kernels(paths, inner):
    """(where, name) of every call of a kernel named in `inner` from a function that is not a
    kernel itself (module level included)."""
    found = []

    def visit(node, in_kernel, path):
        for ch in ast.iter_child_nodes(node):
            k = _is_kernel(ch) if isinstance(ch, (ast.FunctionDef, ast.AsyncFunctionDef)) else in_kernel
            if isinstance(ch, ast.Call) and not in_kernel:
                f = ch.func
                name = f.id if isinstance(f, ast.Name) else f.attr if isinstance(f, ast.Attribute) else None
                if name in inner:
                    found.append((f"{os.path.relpath(path, TOP)}:{ch.lineno}", name))
            visit(ch, k, path)
    for path in paths:
        visit(ast.parse(open(path).read()), False, path)
    return found


@needs_jit
def test_no_python_code_calls_a_kernel_compiled_for_kernels_only():
    """A kernel compiled with njit(inner=True) has no Python wrapper (sprbm_sim._jit): no call of
    one from Python code in src/, tools/ or tests/, and a call at run time is refused by name."""
    inner = {n.name for p in SOURCES for n in ast.walk(ast.parse(open(p).read()))
             if isinstance(n, ast.FunctionDef) and any("inner=True" in ast.unparse(d) for d in n.decorator_list)}
    assert {"rk4_kernel", "dynamics_terms", "cft_kernel"} <= inner
    found = _python_calls_of_inner_kernels(SOURCES + TESTS, inner)
    assert not found, "Python calls of kernels compiled for kernels only (call an entry point): " + \
        "; ".join(f"{w} {n}" for w, n in found)
    import numpy as np
    from sprbm_sim import plant
    with pytest.raises(TypeError, match="sprbm_sim.plant.rk4_combine is compiled for calls from other kernels only"):
        getattr(plant, "rk4_combine")(None, np.zeros(3), np.zeros(3), 1e-3, None)   # by getattr: not a call site


def test_the_inner_call_check_finds_a_call(tmp_path):
    """The check above can fail: a Python function calling an inner kernel is found, a kernel
    calling it is not."""
    bad = tmp_path / "bad.py"
    bad.write_text("@njit(inner=True)\ndef k(x):\n    return x\n\n@njit\ndef j(x):\n    return k(x)\n\n"
                   "def py(x):\n    return mod.k(x)\n")
    assert [n for _, n in _python_calls_of_inner_kernels([str(bad)], {"k"})] == ["k"]


_LINK_ONLY_MODULE = """
import numpy as np
from sprbm_sim._jit import njit

@njit(inner=True)
def square_into(x, out):
    for i in range(x.shape[0]):
        out[i] = x[i] * x[i]

@njit
def first(x):
    out = np.empty_like(x)
    square_into(x, out)
    return out

@njit
def second(x):          # compiled in the second process only, against the cached inner kernel
    out = np.empty_like(x)
    square_into(x, out)
    return out + 1.0
"""

_LINK_ONLY_RUN = """
import sys, numpy as np
sys.path.insert(0, sys.argv[1])
import linkonly as m
x = np.arange(4.0)
f = m.first if sys.argv[2] == "first" else m.second
y = f(x)
lib = m.square_into.overloads[m.square_into.signatures[0]].library
print(type(lib).__name__, lib.get_pointer_to_function("anything"), y.tolist())
"""


@needs_jit
def test_an_inner_kernel_is_linked_into_its_callers_and_cached_for_linking(tmp_path):
    """An inner kernel's library has no machine code of its own (sprbm_sim._jit's link-only
    pipeline: its callers' optimize and emit it); its cache entry, the IR to link, serves a caller
    compiled in a later process, with the same numbers."""
    import subprocess
    import sys
    (tmp_path / "linkonly.py").write_text(_LINK_ONLY_MODULE)
    (tmp_path / "run.py").write_text(_LINK_ONLY_RUN)
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "cache"))
    out = [subprocess.run([sys.executable, str(tmp_path / "run.py"), str(tmp_path), which], env=env,
                          capture_output=True, text=True, check=True).stdout.split(None, 2) for which in ("first", "second")]
    assert out[0] == ["LinkOnlyLibrary", "0", "[0.0, 1.0, 4.0, 9.0]\n"]
    assert out[1] == ["LinkOnlyLibrary", "0", "[1.0, 2.0, 5.0, 10.0]\n"]    # the inner kernel from the cache
    assert glob.glob(str(tmp_path / "cache" / "**" / "linkonly.square_into-*.nbc"), recursive=True)


def test_no_kernel_in_the_ros_adapters():
    """The kernel cache's key leaves the `ros` subpackages out (sprbm_sim/_jit.py): that is sound
    only while none of their modules compiles a kernel."""
    found = []
    for pkg in ("sprbm_sim", "sprbm_control"):
        for path in glob.glob(os.path.join(TOP, "src", pkg, pkg, "ros", "*.py")):
            tree = ast.parse(open(path).read())
            names = {a.asname or a.name for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) for a in n.names}
            if {"njit", "_jit"} & names or "numba" in open(path).read():
                found.append(os.path.relpath(path, TOP))
    assert glob.glob(os.path.join(TOP, "src", "sprbm_sim", "sprbm_sim", "ros", "simulator.py"))
    assert not found, "kernels in the ROS adapters (the kernel cache would not see their changes): " + ", ".join(found)


def test_physics_and_control_import_without_rclpy():
    """Every module of sprbm_sim and sprbm_control outside their `ros` subpackages imports with
    rclpy made unimportable (a meta-path hook that refuses it)."""
    mods = []
    for pkg in ("sprbm_sim", "sprbm_control"):
        root = os.path.join(TOP, "src", pkg, pkg)
        for path in glob.glob(os.path.join(root, "**", "*.py"), recursive=True):
            rel = os.path.relpath(path, root)[:-3].replace(os.sep, ".")
            name = pkg if rel == "__init__" else f"{pkg}.{rel.removesuffix('.__init__')}"
            if rel.split(".")[0] != "ros":
                mods.append(name)
    code = ("import sys\n"
            "class NoRos:\n"
            "    def find_spec(self, name, path=None, target=None):\n"
            "        if name.split('.')[0] in ('rclpy', 'rosidl_runtime_py', 'rclpy_message_converter'):\n"
            "            raise ImportError('rclpy is not importable here: ' + name)\n"
            "sys.meta_path.insert(0, NoRos())\n"
            "import importlib\n"
            f"for m in {sorted(mods)!r}:\n"
            "    importlib.import_module(m)\n"
            "print('ok', len(sys.modules))\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and r.stdout.startswith("ok"), r.stderr[-2000:]


@needs_jit
def test_the_setup_time_kernels_compile_without_ros():
    """compile_once --part plant and --part steps (make test starts the first beside the test
    tools' install and the messages' build, the second after them), and make run's --part
    graph-simulator and graph-controllers (beside the rest's install), run with rclpy and every
    message package made unimportable (one process for the four: what each needs must be
    importable without ROS, whatever the others imported)."""
    parts = {"plant": "kernels: the plant's in", "steps": "kernels: the controllers' steps in",
             "graph-simulator": "kernels: graph-simulator (without ROS) in",
             "graph-controllers": "kernels: graph-controllers (without ROS) in"}
    code = ("import sys\n"
            "class NoRos:\n"
            "    def find_spec(self, name, path=None, target=None):\n"
            "        if name.split('.')[0] in ('rclpy', 'rosidl_runtime_py') or name.endswith('_msgs') \\\n"
            "                or name.startswith('sprbm_interfaces'):\n"
            "            raise ImportError('not importable here: ' + name)\n"
            "sys.meta_path.insert(0, NoRos())\n"
            "from sprbm_bringup import compile_once\n"
            f"for part in {list(parts)!r}:\n"
            "    assert compile_once.main(['--part', part]) == 0, part\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stdout + r.stderr[-2000:]
    assert all(says in r.stdout for says in parts.values()), r.stdout
