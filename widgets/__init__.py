"""The Qt desktop layer, installed as ``skinviz.widgets``. It imports skinviz, never the reverse."""
