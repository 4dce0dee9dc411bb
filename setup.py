"""Build of the C furrow rasterizer (skinviz._furrows); all metadata lives in pyproject.toml."""
from setuptools import Extension, setup

setup(
    ext_modules=[
        Extension(
            "skinviz._furrows",
            sources=["skinviz/_furrows/furrows.c", "skinviz/_furrows/module.c"],
            include_dirs=["skinviz/_furrows"],
            extra_compile_args=["-O3", "-std=c99", "-Wall", "-Wextra", "-fno-math-errno", "-pthread"],
            extra_link_args=["-pthread"],  # the core draws the two fields on two threads from 1024^2 up
        )
    ]
)
