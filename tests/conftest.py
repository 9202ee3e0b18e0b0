import atexit
import os
import shutil
import tempfile

os.environ.setdefault("MUJOCO_GL", "egl")
# Every test session compiles the kernels afresh (its own numba cache, removed at exit), so a stale
# cache can never hide an edit; subprocesses that tests start share it.
_NUMBA_CACHE = tempfile.mkdtemp(prefix="furuta-gym-numba-cache-")
os.environ["NUMBA_CACHE_DIR"] = _NUMBA_CACHE
atexit.register(shutil.rmtree, _NUMBA_CACHE, ignore_errors=True)
