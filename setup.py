"""The one compiled extension: PCCTP-AO*'s search core (`shared/planning/_core.pyx`).

Everything else about the package is declared in `pyproject.toml`. A source install needs a
C++ compiler, as scikit-learn's does.
"""

from Cython.Build import cythonize
from setuptools import Extension, setup

setup(
    ext_modules=cythonize(
        [
            Extension(
                "shared.planning._core",
                ["shared/planning/_core.pyx"],
                language="c++",
                extra_compile_args=["-O3", "-std=c++17"],
            )
        ],
        compiler_directives={"language_level": "3"},
    )
)
