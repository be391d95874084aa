"""Only the install-time build of the C step backend (everything else is in pyproject.toml).

The extension is optional: without a C compiler (or cffi) the install still succeeds, with a
warning, and the controller runs on the numpy core (docs/backend.md). ``GSQ_CSTEP_BUILD=0``
in the environment leaves it out altogether: a pure-Python wheel (``py3-none-any``) for another
platform (docs/deploy.md).
"""
import os

from setuptools import setup
from setuptools.command.build_ext import build_ext


class OptionalBuildExt(build_ext):
    """build_ext that turns a failed build of the C step into a warning."""

    def run(self):
        try:
            super().run()
        except Exception as e:  # noqa: BLE001 - no compiler, no headers: any failure
            self._skip(e)

    def build_extension(self, ext):
        try:
            super().build_extension(ext)
        except Exception as e:  # noqa: BLE001
            self._skip(e)

    @staticmethod
    def _skip(e):
        print(f"WARNING: the C step backend (gs_cstep._cstep) was not built ({e}); "
              "gsq runs the numpy core (docs/backend.md)")


if os.environ.get("GSQ_CSTEP_BUILD", "1") == "0":
    setup()
else:
    setup(cmdclass={"build_ext": OptionalBuildExt}, cffi_modules=["gs_cstep/_build.py:ffibuilder"])
