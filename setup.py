"""Package list for setuptools: the repository root is the ``cell`` package, and every package
below core/ and plugins/ is installed under it (``cell.core``, ``cell.plugins.pose`` …), so the
distribution claims no generic top-level name. Everything else lives in pyproject.toml."""

from setuptools import find_packages, setup
from setuptools.command.build_py import build_py

_SUB = find_packages(include=["core", "core.*", "plugins", "plugins.*"])


class _BuildPy(build_py):
    """Leave this file out of the ``cell`` package (the root folder is that package)."""

    def find_package_modules(self, package, package_dir):  # type: ignore[no-untyped-def]
        mods = super().find_package_modules(package, package_dir)
        return [m for m in mods if not (package == "cell" and m[1] == "setup")]


setup(
    packages=["cell"] + [f"cell.{p}" for p in _SUB],
    package_data={f"cell.{p}": ["*.json", "*.toml", "*.urdf", "*.obj", "*.safetensors", "*.md", "assets/*", "weights/*"]
                  for p in _SUB},
    cmdclass={"build_py": _BuildPy},
)
