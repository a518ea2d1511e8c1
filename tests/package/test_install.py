import subprocess
import sys

import p3dof


def test_all_names_exist():
    for name in p3dof.__all__:
        assert hasattr(p3dof, name), name


def test_exception_tree():
    for e in (p3dof.GeometryError, p3dof.UnreachableError, p3dof.AssemblyError, p3dof.InvalidInputError):
        assert issubclass(e, p3dof.P3dofError)
    assert issubclass(p3dof.InvalidInputError, ValueError)


_NO_POSIX = r"""
import importlib, importlib.abc, pkgutil, sys
POSIX_ONLY = {"fcntl", "termios", "tty", "pty", "resource", "pwd", "grp", "crypt", "readline"}

class Block(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in POSIX_ONLY:
            raise ImportError(f"{name} is not available (as on Windows)")
        return None

for m in list(sys.modules):
    if m.split(".")[0] in POSIX_ONLY:
        del sys.modules[m]
sys.meta_path.insert(0, Block())
import p3dof, solvers
bad = []
n = 0
for pkg in (p3dof, solvers):
    for info in pkgutil.walk_packages(pkg.__path__, pkg.__name__ + "."):
        if info.name.endswith("__main__"):
            continue  # running the CLI is not importing it
        n += 1
        try:
            importlib.import_module(info.name)
        except ImportError as e:
            if any(p in str(e) for p in POSIX_ONLY):
                bad.append(f"{info.name}: {e}")
        except Exception:
            pass  # an optional dependency that is missing here is another test's business
print(n, "modules")
print("\n".join(bad))
sys.exit(1 if bad else 0)
"""


def test_every_module_imports_without_posix_only_modules():
    """Windows has no fcntl, termios, tty, pty, resource, pwd, grp: no module of p3dof imports them at
    import time (the code that needs them imports them where it runs: the terminal levelling, the pty
    emulator)."""
    r = subprocess.run([sys.executable, "-c", _NO_POSIX], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr
    assert int(r.stdout.split()[0]) > 50
