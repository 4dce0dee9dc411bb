"""Build of the C furrow rasterizer (skinviz.wrinkles._furrows); all metadata lives in pyproject.toml."""
from setuptools import Extension, setup

setup(
    ext_modules=[
        Extension(
            "skinviz.wrinkles._furrows",
            sources=["skinviz/wrinkles/_furrows/furrows.c", "skinviz/wrinkles/_furrows/surface.c",
                     "skinviz/wrinkles/_furrows/surface_trace.c", "skinviz/wrinkles/_furrows/surface_raster.c",
                     "skinviz/wrinkles/_furrows/skeleton.c", "skinviz/wrinkles/_furrows/gauss.c",
                     "skinviz/wrinkles/_furrows/module.c"],
            include_dirs=["skinviz/wrinkles/_furrows"],
            extra_compile_args=["-O3", "-std=c99", "-Wall", "-Wextra", "-fno-math-errno", "-pthread"],
            extra_link_args=["-pthread"],  # the core draws the two fields on two threads from 1024^2 up
        )
    ]
)
