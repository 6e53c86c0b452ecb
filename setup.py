"""Where the import packages are: pyproject.toml says everything else about the distribution.

Each top-level folder keeps the design card's name and holds an import package of another name
(cli/ is staf_cli), which pyproject.toml's package discovery cannot express, so the packages are
found here: each root below and every subpackage setuptools finds in its folder. Build
backends run this file as __main__; tests read PACKAGE_DIRS and PACKAGE_DATA from it.
"""

from setuptools import find_packages, setup

PACKAGE_DIRS = {"staf_deploy": "staf_deploy", "staf_export": "export/staf_export",
                "staf_cli": "cli", "staf_models": "models"}
PACKAGE_DATA = {"staf_models": ["*.onnx", "*.md"]}


def packages():
    """Every root of PACKAGE_DIRS and every subpackage found in its folder."""
    return [name + ("." + sub if sub else "") for name, folder in PACKAGE_DIRS.items()
            for sub in ["", *find_packages(folder)]]


if __name__ == "__main__":
    setup(packages=packages(), package_dir=PACKAGE_DIRS, package_data=PACKAGE_DATA)
