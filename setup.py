"""Package discovery (the rest of the metadata is in pyproject.toml).

Every package is found, none is listed by hand: the packages under ``graspsim/``, and the
repository's ``controllers/`` and ``mjcf/`` folders installed as ``graspsim.controllers`` and
``graspsim.mjcf`` with all their subpackages.
"""

from setuptools import find_packages, setup

MAPPED = {"graspsim.controllers": "controllers", "graspsim.mjcf": "mjcf"}

packages = find_packages(include=["graspsim", "graspsim.*"])
package_dir = {"graspsim": "graspsim"}
for name, folder in MAPPED.items():
    packages.append(name)
    package_dir[name] = folder
    for sub in find_packages(folder):
        packages.append(f"{name}.{sub}")
        package_dir[f"{name}.{sub}"] = f"{folder}/{sub.replace('.', '/')}"

setup(packages=packages, package_dir=package_dir)
