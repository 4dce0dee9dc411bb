"""The control panel of thesis sec. 5.1 (Figure 5.1), numbered as there.

(1) Body part + Read. (2) Reset view / Reset light. (3) Display: Overview, Edit vectors, Height
field, Wrinkles. (4) Direction vectors: Only edited, Initialize, Interpolate (+ the interpolation
method, and for parallel transport each edit's reach in mm and the minimum crossing angle). (5) Quit. (6) Weight of the selected vertex, 0 to 10. (7) Wrinkles: Scale 0.5 to 2,
Generate, Noise 0 to 1, Bump 0 to 1, Remake (+ the texture resolution and *Live preview*, beyond
the thesis). (8) Skin material: BRDF1, BRDF2 or Blinn ("Use parameters below") with Melanin,
Blood, Specular 0 to 1 and Shininess 0 to 128.

Parameter controls write to the :class:`~skinviz.session.Session` directly (one event per user
change; the moves of one slider make one undo step, sealed on release). Actions that need the
window (Read, which may fail and shows a dialog; Generate; Quit ...) are Qt signals of the panel.
The panel refreshes itself from the session's events with its own signals blocked, so a refresh
never writes back.

Layout for a 1280 x 720 screen: (1)-(3) always shown; (4)+(6), (7) and (8) on the tabs
"Vectors", "Wrinkles" and "Skin"; (5) Quit at the bottom. Every control has a tooltip with the
thesis's name and its range or choices (read from :mod:`skinviz.params`).
"""
from __future__ import annotations

from typing import Any, Callable

from PySide6.QtCore import Qt, Signal
from PySide6.QtWidgets import (QButtonGroup, QCheckBox, QComboBox, QDoubleSpinBox, QFormLayout, QGroupBox,
                               QHBoxLayout, QLabel, QPushButton, QRadioButton, QSlider, QTabWidget, QVBoxLayout,
                               QWidget)

from skinviz.geometry.mesh import PARTS
from skinviz import params as P
from skinviz.params import (
    FURROW_METHOD_LABELS,
    INTERPOLATION_METHODS,
    WEIGHT_RANGE,
    FurrowParams,
    InterpolationParams,
    ShadingParams,
    param_range,
)
from skinviz.session import Session, SessionEvent

#: The panel's range of the transport reach (mm; a project may name more, up to the parameter's range).
REACH_RANGE = (5.0, 500.0)

__all__ = ["FloatControl", "ControlPanel", "DISPLAY_MODES", "LIGHTINGS", "RESOLUTIONS", "FILE_ENTRY"]

#: The Body part box's entry while a mesh file (not a bundled part) is loaded.
FILE_ENTRY = "(file)"


def _range_tip(name: str, what: str, lo: float, hi: float) -> str:
    return f"<b>{name}</b> ({what})<br>Range {lo:g} to {hi:g}."

#: (mode, label) of sec. 5.1 (3).
DISPLAY_MODES = tuple((m, P.DISPLAY_MODE_LABELS[m]) for m in P.DISPLAY_MODES)
#: (lighting, label) of sec. 5.1 (8).
LIGHTINGS = tuple(P.LIGHTING_LABELS.items())
RESOLUTIONS = P.RESOLUTIONS
_METHOD_LABELS = P.INTERPOLATION_LABELS


class FloatControl(QWidget):
    """A slider and a spin box showing one number in ``[lo, hi]``.

    ``valueChanged(float)`` fires on every user change (not on :meth:`set_value`),
    ``editingFinished()`` when the slider is released or the spin box's editing ends.
    """

    valueChanged = Signal(float)
    editingFinished = Signal()

    def __init__(self, lo: float, hi: float, value: float, *, decimals: int = 3, steps: int = 1000,
                 parent: QWidget | None = None) -> None:
        super().__init__(parent)
        self.lo, self.hi, self.steps = float(lo), float(hi), int(steps)
        self.slider = QSlider(Qt.Orientation.Horizontal)
        self.slider.setRange(0, self.steps)
        self.spin = QDoubleSpinBox()
        self.spin.setRange(self.lo, self.hi)
        self.spin.setDecimals(decimals)
        self.spin.setSingleStep((self.hi - self.lo) / 100.0)
        self.spin.setKeyboardTracking(False)
        lay = QHBoxLayout(self)
        lay.setContentsMargins(0, 0, 0, 0)
        lay.addWidget(self.slider, 3)
        lay.addWidget(self.spin, 1)
        self.set_value(value)
        self.slider.valueChanged.connect(self._from_slider)
        self.slider.sliderReleased.connect(self.editingFinished)
        self.spin.valueChanged.connect(self._from_spin)
        self.spin.editingFinished.connect(self.editingFinished)

    def setToolTip(self, tip: str) -> None:  # noqa: N802 - Qt's name
        super().setToolTip(tip)
        self.slider.setToolTip(tip)
        self.spin.setToolTip(tip)

    def value(self) -> float:
        return float(self.spin.value())

    def set_value(self, value: float) -> None:
        """Show ``value`` without emitting anything."""
        for w in (self.slider, self.spin):
            w.blockSignals(True)
        self.spin.setValue(float(value))
        self.slider.setValue(self._to_step(float(value)))
        for w in (self.slider, self.spin):
            w.blockSignals(False)

    def _to_step(self, v: float) -> int:
        return int(round((v - self.lo) / (self.hi - self.lo) * self.steps)) if self.hi > self.lo else 0

    def _from_slider(self, i: int) -> None:
        v = round(self.lo + (self.hi - self.lo) * i / self.steps, self.spin.decimals())
        self.spin.blockSignals(True)
        self.spin.setValue(v)
        self.spin.blockSignals(False)
        self.valueChanged.emit(float(self.spin.value()))

    def _from_spin(self, v: float) -> None:
        self.slider.blockSignals(True)
        self.slider.setValue(self._to_step(v))
        self.slider.blockSignals(False)
        self.valueChanged.emit(float(v))
        if not self.slider.isSliderDown():
            self.editingFinished.emit()


class ControlPanel(QWidget):
    """Every control of the thesis's panel, bound to ``session`` (see the module docs)."""

    readRequested = Signal(str)           # (1) body part name
    resetViewRequested = Signal()         # (2)
    resetLightRequested = Signal()        # (2)
    interpolateRequested = Signal()       # (4)
    quitRequested = Signal()              # (5)
    generateRequested = Signal()          # (7)
    remakeRequested = Signal()            # (7)
    editFinished = Signal()               # a slider released: time for full resolution
    liveChanged = Signal(bool)
    overlayChanged = Signal(bool)         # wrinkles under the vectors in Edit vectors mode

    def __init__(self, session: Session, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        self.session = session
        self.fields_provider: Callable[[], Any] = lambda: None  # the fields on screen (the window's view)
        self.grid: tuple[int, int, int] | None = None  # (resolution, width, height) of the shown maps
        s = session.project
        root = QVBoxLayout(self)
        root.setContentsMargins(4, 4, 4, 4)
        root.setSpacing(4)

        # (1) body part
        box = QGroupBox("Body part")
        lay = QHBoxLayout(box)
        self.part = QComboBox()
        self.part.addItems(list(PARTS))
        self.part.setToolTip("<b>Body part</b> (sec. 5.1 (1)): the bundled mesh that Read loads, with its preset."
                             f"<br>Choices: {', '.join(PARTS)}; {FILE_ENTRY} while a mesh file is open.")
        self.read_button = QPushButton("Read")
        self.read_button.setToolTip("<b>Read</b> (sec. 5.1 (1)): load the selected body part (asks to save first).")
        self.read_button.clicked.connect(lambda: self.readRequested.emit(self.part.currentText()))
        lay.addWidget(self.part, 1)
        lay.addWidget(self.read_button)
        root.addWidget(box)

        # (2) view and light
        box = QGroupBox("View and light")
        lay = QHBoxLayout(box)
        self.reset_view_button = QPushButton("Reset view")
        self.reset_light_button = QPushButton("Reset light")
        self.reset_view_button.setToolTip("<b>Reset view</b> (sec. 5.1 (2)): the initial camera, the mesh framed.")
        self.reset_light_button.setToolTip("<b>Reset light</b> (sec. 5.1 (2)): the light from the viewer, (0, 0, 1)."
                                           "<br>Right-drag in the view moves the light.")
        self.reset_view_button.clicked.connect(self.resetViewRequested)
        self.reset_light_button.clicked.connect(self.resetLightRequested)
        lay.addWidget(self.reset_view_button)
        lay.addWidget(self.reset_light_button)
        root.addWidget(box)

        # (3) display
        box = QGroupBox("Display")
        lay = QVBoxLayout(box)
        self.mode_group = QButtonGroup(self)
        self.mode_buttons: dict[str, QRadioButton] = {}
        for k, (mode, label) in enumerate(DISPLAY_MODES):
            b = QRadioButton(label)
            b.setToolTip(f"<b>Display: {label}</b> (sec. 5.1 (3)). Shortcut {k + 1}.<br>Modes: "
                         + ", ".join(P.DISPLAY_MODE_LABELS[m] for m in P.DISPLAY_MODES) + ".")
            self.mode_group.addButton(b, k)
            self.mode_buttons[mode] = b
            lay.addWidget(b)
        self.overlay = QCheckBox("Wrinkles under the vectors")
        self.overlay.setToolTip("Edit vectors mode over the wrinkles instead of the white mesh, to watch the "
                                "live preview while editing (not in the thesis). Shortcut O.")
        self.overlay.toggled.connect(self.overlayChanged)
        lay.addWidget(self.overlay)
        self.mode_group.idClicked.connect(lambda k: self.session.set_mode(DISPLAY_MODES[k][0]))
        root.addWidget(box)

        self.tabs = QTabWidget()
        self.tabs.setDocumentMode(True)
        root.addWidget(self.tabs)

        # (4) direction vectors, (6) weight
        box = QWidget()
        form = QFormLayout(box)
        self.only_edited = QCheckBox("Only edited")
        self.only_edited.setToolTip("<b>Only edited</b> (sec. 5.1 (4)): show the vectors of edited vertices only.")
        self.only_edited.toggled.connect(self.session.set_only_edited)
        form.addRow(self.only_edited)
        self.method = QComboBox()
        for m in INTERPOLATION_METHODS:
            self.method.addItem(_METHOD_LABELS.get(m, m), m)
        self.method.setToolTip("<b>Interpolation method</b> of the direction fields (sec. 3.1; beyond the thesis"
                               " but its inverse distance).<br>Choices: "
                               + ", ".join(_METHOD_LABELS.get(m, m) for m in INTERPOLATION_METHODS)
                               + ".<br>Geodesic (exact) takes seconds on the bundled parts; it runs in the background.")
        self.method.currentIndexChanged.connect(
            lambda i: self.session.set_interpolation(method=self.method.itemData(i)))
        form.addRow("Method", self.method)
        ip = s.interpolation
        self.reach = FloatControl(*REACH_RANGE, ip.reach_mm, decimals=1)
        self.min_crossing = FloatControl(*param_range(InterpolationParams, "min_crossing_deg"), ip.min_crossing_deg,
                                         decimals=1)
        self._bind(self.reach, lambda v: self.session.set_interpolation(reach_mm=v, group=("interpolation", "reach")))
        self._bind(self.min_crossing, lambda v: self.session.set_interpolation(
            min_crossing_deg=v, group=("interpolation", "min_crossing")))
        self.reach.setToolTip(_range_tip("Reach (mm)", "parallel transport, beyond the thesis: the distance along the"
                                         " surface at which an edit's pull has fallen to half; beyond it the default"
                                         " field", *REACH_RANGE))
        self.min_crossing.setToolTip(_range_tip("Min crossing (°)", "parallel transport, beyond the thesis: the"
                                                " smallest angle between the two families kept away from edits that"
                                                " cross at less", *param_range(InterpolationParams,
                                                                               "min_crossing_deg")))
        form.addRow("Reach (mm)", self.reach)
        form.addRow("Min crossing (°)", self.min_crossing)
        row = QHBoxLayout()
        self.initialize_button = QPushButton("Initialize")
        self.interpolate_button = QPushButton("Interpolate")
        self.initialize_button.setToolTip("<b>Initialize</b> (sec. 5.1 (4)): remove every edit, back to the initial "
                                          "fields (Edit > Undo brings them back).")
        self.interpolate_button.setToolTip("<b>Interpolate</b> (sec. 5.1 (4)): interpolate the fields from the edits"
                                           " (and the wrinkles, with Live preview).")
        self.initialize_button.clicked.connect(self.session.initialize)
        self.interpolate_button.clicked.connect(self.interpolateRequested)
        row.addWidget(self.initialize_button)
        row.addWidget(self.interpolate_button)
        form.addRow(row)
        self.weight = FloatControl(*WEIGHT_RANGE, 1.0, decimals=2)
        self.weight.setToolTip(_range_tip("Weight λ", "sec. 5.1 (6), of the selected vertex's edit", *WEIGHT_RANGE))
        self.weight.valueChanged.connect(self._weight_changed)
        self.weight.editingFinished.connect(self._finished)
        self.weight_label = QLabel("Weight")
        form.addRow(self.weight_label, self.weight)
        self.selected_label = QLabel("")
        form.addRow(self.selected_label)
        keys = QLabel("Keys in the view: Up/Down pick d1/d2, Left/Right rotate, +/- magnitude "
                      f"({P.MAGNITUDE_RANGE[0]:g} to {P.MAGNITUDE_RANGE[1]:g}), Delete removes the edit.")
        keys.setWordWrap(True)
        form.addRow(keys)
        self.tabs.addTab(box, "Vectors")

        # (7) wrinkles
        box = QWidget()
        form = QFormLayout(box)
        self.scale = FloatControl(*param_range(FurrowParams, "scale"), s.furrows.scale)
        self.noise = FloatControl(*param_range(FurrowParams, "noise"), s.furrows.noise)
        self.bump = FloatControl(*param_range(FurrowParams, "bump"), s.furrows.bump)
        self._bind(self.scale, lambda v: self.session.set_furrows(scale=v, group=("furrows", "scale")))
        self._bind(self.noise, lambda v: self.session.set_furrows(noise=v, group=("furrows", "noise")))
        self._bind(self.bump, lambda v: self.session.set_furrows(bump=v, group=("furrows", "bump")))
        self.scale.setToolTip(_range_tip("Scale", "k_scale, sec. 5.1 (7), eq. 5.2-5.4: furrow width and depth",
                                         *param_range(FurrowParams, "scale")))
        self.noise.setToolTip(_range_tip("Noise", "k_noise, sec. 5.1 (7): irregularity of the furrows",
                                         *param_range(FurrowParams, "noise")))
        self.bump.setToolTip(_range_tip("Bump", "k_bump, sec. 5.1 (7), eq. 4.10: strength of the normal map",
                                        *param_range(FurrowParams, "bump")))
        self.generate_button = QPushButton("Generate")
        self.remake_button = QPushButton("Remake")
        self.generate_button.clicked.connect(self.generateRequested)
        self.remake_button.clicked.connect(self.remakeRequested)
        self.generate_button.setToolTip("<b>Generate</b> (sec. 5.1 (7)): new wrinkles from the fields and the scale.")
        self.remake_button.setToolTip("<b>Remake</b> (sec. 5.1 (7)): the same furrows with new noise and bump "
                                      "(fast).")
        self.furrow_method = _choice_box(
            FURROW_METHOD_LABELS, lambda m: self.session.set_furrows(method=m),
            "<b>Furrow method</b> (beyond the thesis): <i>On the surface</i> traces the furrows of sec. 3.3 on the"
            " mesh in millimetres, the same pattern at every resolution and in the preview; <i>In texture space</i>"
            " is the thesis's 2D rasterizer, whose furrows are sized in texels.")
        form.addRow("Furrows", self.furrow_method)
        self.layout_kind = _choice_box(
            P.PROJECTION_LABELS, lambda k: self.session.set_projection(kind=k),
            "<b>Layout</b> of the wrinkle texture (sec. 3.2 and beyond): the <i>chart atlas</i> covers the whole"
            " surface one to one (right from every side); <i>planar</i> and <i>cylindrical</i> are the thesis's"
            " projections along the project's axis; <i>conformal</i> is libigl's LSCM; <i>the mesh's own UVs</i>"
            " those of its file (refused when missing or overlapping).")
        form.addRow("Layout", self.layout_kind)
        form.addRow("Scale", self.scale)
        form.addRow(self.generate_button)
        form.addRow("Noise", self.noise)
        form.addRow("Bump", self.bump)
        form.addRow(self.remake_button)
        self.resolution = QComboBox()
        self.resolution.setToolTip("<b>Resolution</b> of the wrinkle texture (beyond the thesis): the grid's texels,"
                                   " width x height.<br>Choices along the longer side: "
                                   + ", ".join(str(r) for r in RESOLUTIONS) + ".")
        self.resolution.currentIndexChanged.connect(self._resolution_changed)
        form.addRow("Resolution", self.resolution)
        self.live = QCheckBox("Live preview")
        self.live.setChecked(True)
        self.live.setToolTip("<b>Live preview</b> (beyond the thesis): interpolate and generate on every edit, "
                             "at a low resolution while dragging.")
        self.live.toggled.connect(self.liveChanged)
        form.addRow(self.live)
        self.tabs.addTab(box, "Wrinkles")

        # (8) skin material
        box = QWidget()
        form = QFormLayout(box)
        self.lighting_group = QButtonGroup(self)
        self.lighting_buttons: dict[str, QRadioButton] = {}
        for k, (lighting, label) in enumerate(LIGHTINGS):
            b = QRadioButton(label)
            b.setToolTip(f"<b>Skin material: {label}</b> (sec. 5.1 (8)).<br>Choices: "
                         + ", ".join(P.LIGHTING_LABELS.values()) + ".")
            self.lighting_group.addButton(b, k)
            self.lighting_buttons[lighting] = b
            form.addRow(b)
        self.lighting_group.idClicked.connect(lambda k: self.session.set_shading(lighting=LIGHTINGS[k][0]))
        self.melanin = FloatControl(*param_range(ShadingParams, "melanin"), s.shading.melanin)
        self.blood = FloatControl(*param_range(ShadingParams, "blood"), s.shading.blood)
        self.specular = FloatControl(*param_range(ShadingParams, "specular"), s.shading.specular)
        self.shininess = FloatControl(*param_range(ShadingParams, "shininess"), s.shading.shininess, decimals=1,
                                      steps=1280)
        for name in ("melanin", "blood", "specular", "shininess"):
            self._bind(getattr(self, name), _shading_setter(self.session, name))
            form.addRow(name.capitalize(), getattr(self, name))
            getattr(self, name).setToolTip(_range_tip(name.capitalize(), "sec. 5.1 (8), with Use parameters below",
                                                      *param_range(ShadingParams, name)))
        self.tabs.addTab(box, "Skin")
        for i, tip in enumerate(("(4) direction vectors and (6) the weight", "(7) wrinkles",
                                 "(8) skin material")):
            self.tabs.setTabToolTip(i, f"Sec. 5.1 {tip}")

        # (5) quit
        self.quit_button = QPushButton("Quit")
        self.quit_button.setToolTip("<b>Quit</b> (sec. 5.1 (5)): close the window (asks to save unsaved changes).")
        self.quit_button.clicked.connect(self.quitRequested)
        root.addWidget(self.quit_button)
        root.addStretch(1)

        self._unsubscribe = session.subscribe(self.on_event)
        self.refresh()

    def _bind(self, control: FloatControl, setter: Callable[[float], Any]) -> None:
        control.valueChanged.connect(setter)
        control.editingFinished.connect(self._finished)

    def _finished(self) -> None:
        self.session.seal()
        self.editFinished.emit()

    def _weight_changed(self, v: float) -> None:
        if self.session.selected is not None:
            self.session.set_weight(v, fields=self.fields_provider())

    def set_grid(self, resolution: int, width: int, height: int) -> None:
        """The grid of the maps on screen (the Resolution box shows real grid sizes)."""
        g = (int(resolution), int(width), int(height))
        if g != self.grid:
            self.grid = g
            self.refresh()

    def grid_label(self, r: int) -> str:
        """``"460 x 512"``: the grid at resolution ``r`` (scaled from the shown one's aspect)."""
        g = self.grid
        if g is None or g[0] <= 0:
            return f"{r} x {r}"
        res, w, h = g
        if r == res:
            return f"{w} x {h}"
        return f"{max(1, round(w * r / res))} x {max(1, round(h * r / res))}"

    def _resolution_changed(self, i: int) -> None:
        r = self.resolution.itemData(i)
        if r is not None and r != self.session.project.projection.resolution:
            self.session.set_projection(resolution=int(r))

    # -- refresh from the session -----------------------------------------------------------
    def on_event(self, ev: SessionEvent) -> None:
        self.refresh()

    def refresh(self) -> None:
        """Show the session's state in every control, emitting nothing."""
        s = self.session
        p = s.project
        widgets = [self.part, self.mode_group, self.only_edited, self.method, self.furrow_method, self.layout_kind,
                   self.resolution,
                   self.lighting_group,
                   self.overlay,
                   *self.mode_buttons.values(), *self.lighting_buttons.values()]
        for w in widgets:
            w.blockSignals(True)
        try:
            k = self.part.findText(FILE_ENTRY)
            if p.part is not None and p.part in PARTS:
                if k >= 0:
                    self.part.removeItem(k)
                self.part.setCurrentText(p.part)
            else:
                if k < 0:
                    self.part.addItem(FILE_ENTRY)
                self.part.setCurrentText(FILE_ENTRY)
            self.mode_buttons[s.mode].setChecked(True)
            self.only_edited.setChecked(s.only_edited)
            self.method.setCurrentIndex(max(0, self.method.findData(p.interpolation.method)))
            self.furrow_method.setCurrentIndex(max(0, self.furrow_method.findData(p.furrows.method)))
            self.layout_kind.setCurrentIndex(max(0, self.layout_kind.findData(p.projection.kind)))
            self.resolution.clear()
            res = sorted(set(RESOLUTIONS) | {p.projection.resolution})
            for r in res:
                self.resolution.addItem(self.grid_label(r), r)
            self.resolution.setCurrentIndex(res.index(p.projection.resolution))
            self.lighting_buttons[p.shading.lighting].setChecked(True)
        finally:
            for w in widgets:
                w.blockSignals(False)
        self.reach.set_value(p.interpolation.reach_mm)
        self.min_crossing.set_value(p.interpolation.min_crossing_deg)
        for w in (self.reach, self.min_crossing):
            w.setEnabled(p.interpolation.method == "transport")
        self.scale.set_value(p.furrows.scale)
        self.noise.set_value(p.furrows.noise)
        self.bump.set_value(p.furrows.bump)
        for name in ("melanin", "blood", "specular", "shininess"):
            getattr(self, name).set_value(getattr(p.shading, name))
        sel = s.selected
        self.weight.setEnabled(sel is not None)
        self.weight_label.setEnabled(sel is not None)
        c = s.constraint() if sel is not None else None
        self.weight.set_value(c.weight if c is not None else 1.0)
        if sel is None:
            self.selected_label.setText("Edit vectors: click a vertex")
        else:
            self.selected_label.setText(f"Vertex {sel}" + (" (edited)" if c is not None else ""))
        blinn = p.shading.lighting == "blinn"
        for name in ("melanin", "blood", "specular", "shininess"):
            getattr(self, name).setEnabled(blinn)

    def close_session(self) -> None:
        self._unsubscribe()


def _choice_box(labels: dict[str, str], choose: Callable[[str], Any], tip: str) -> QComboBox:
    """A combo box of ``labels`` (value -> label) that calls ``choose(value)`` on a change."""
    box = QComboBox()
    for value, label in labels.items():
        box.addItem(label, value)
    box.setToolTip(tip)
    box.currentIndexChanged.connect(lambda i: choose(box.itemData(i)))
    return box


def _shading_setter(session: Session, name: str) -> Callable[[float], None]:
    return lambda v: session.set_shading(**{name: v}, group=("shading", name))
