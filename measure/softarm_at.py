"""Run the softarm CLI from a frozen copy of the package (``git archive`` of one commit),
so measurement runs keep the code they started with while the worktree changes.
usage: python measure/softarm_at.py CODE_DIR ARGS..."""
import sys

code = sys.argv.pop(1)
# the editable install's finder would import the worktree's live code instead
sys.meta_path = [f for f in sys.meta_path if "editable" not in repr(f).lower()]
sys.path.insert(0, code)
from softarm_cli.cli import app  # noqa: E402

assert __import__("softarm_cli").__file__.startswith(code), "not the frozen copy"
app()
