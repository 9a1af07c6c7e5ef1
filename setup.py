"""Package list for setuptools: the repository root is the ``cell`` package, and every package
below core/ and plugins/ is installed under it (``cell.core``, ``cell.plugins.pose`` …), so the
distribution claims no generic top-level name. Everything else lives in pyproject.toml."""

from setuptools import find_packages, setup

_SUB = find_packages(include=["core", "core.*", "plugins", "plugins.*"])

setup(
    packages=["cell"] + [f"cell.{p}" for p in _SUB],
    package_data={f"cell.{p}": ["*.json", "*.toml", "*.urdf", "*.obj", "*.safetensors", "*.md", "assets/*", "weights/*"]
                  for p in _SUB},
)
