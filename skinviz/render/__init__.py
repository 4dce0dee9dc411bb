"""VTK rendering: the only package that imports VTK / PyVista."""
