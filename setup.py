"""Build configuration that pyproject.toml cannot state: which folders become which packages.

Every ``multiscale*`` package is found on its own (a new subpackage needs no edit here), and the
decks and preset scenes, kept at the top level of the repository, are installed inside the
package (``multiscale/dem_inputs``, ``multiscale/scenes``, ``multiscale/scenes/data``) where
:mod:`multiscale._shipped` finds them. Metadata, version and the console script are in
pyproject.toml.
"""

from setuptools import find_packages, setup

DATA = {"multiscale.dem_inputs": "dem_inputs", "multiscale.scenes": "scenes", "multiscale.scenes.data": "scenes/data"}

setup(
    packages=find_packages(include=["multiscale", "multiscale.*"]) + list(DATA),
    package_dir=DATA,
    package_data={"multiscale.dem_inputs": ["*"], "multiscale.scenes": ["*.toml"], "multiscale.scenes.data": ["*"],
                  "multiscale.report": ["*.json"]},
)
