"""What a fresh interpreter loads: the import-layering tests run their imports in a subprocess, so modules this
test process already holds do not hide an import."""
import subprocess
import sys


def loaded_after(imports: str, prefixes: tuple[str, ...], cwd=None) -> list[str]:
    """Modules starting with one of `prefixes` that a fresh interpreter has loaded after `imports`."""
    code = (f"import sys\n{imports}\n"
            f"print(' '.join(sorted(m for m in sys.modules if m.startswith({prefixes!r}))))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=cwd)
    return out.stdout.split()
