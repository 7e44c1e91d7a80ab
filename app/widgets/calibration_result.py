"""The calibration wizard's last pages: solve (residuals, leave-one-out, pose, top view) and save.

Pages of :class:`~app.widgets.calibration_wizard.QtCalibrationWizard`;
they show what :func:`app.core.calib.calibration.calibrate` returned and call the
wizard's ``solve`` and ``save``.
"""
from __future__ import annotations

import numpy as np
import pyqtgraph as pg
from PySide6.QtCore import Qt
from PySide6.QtGui import QColor
from PySide6.QtWidgets import (
    QAbstractItemView,
    QCheckBox,
    QComboBox,
    QFileDialog,
    QGridLayout,
    QHBoxLayout,
    QHeaderView,
    QLabel,
    QLineEdit,
    QPushButton,
    QTableWidget,
    QTableWidgetItem,
    QVBoxLayout,
    QWizard,
    QWizardPage,
)

from app.core.calib.calibration import Calibration
from app.core.calib.checks import calibration_warnings_for_trial
from app.core.calib.distortion import ALL_TERMS
from app.core.errors import ArmcapError
from app.widgets.control_points import BAD_STYLE, WARN_STYLE, ImageView, make_label


# --------------------------------------------------------------------------- page 5
class SolvePage(QWizardPage):
    HEAD = ("point", "du\n(px)", "dv\n(px)", "residual\n(px)", "left out\n(px)", "RMS without\n(px)")
    HEAD_TIPS = ("control point", "reprojection error along u (image x), pixels",
                 "reprojection error along v (image y, down), pixels", "length of the reprojection error, pixels",
                 "the point's error when the camera is solved without it (leave-one-out), pixels",
                 "RMS error of the other points when this one is left out, pixels")

    def __init__(self, wiz: QWizard):
        super().__init__()
        self.wiz = wiz
        self.setTitle("Solve the camera")
        self.model = QComboBox()
        self.model.addItems(["DLT-11 (no lens distortion)", "DLT-11 + lens distortion"])
        self.terms = {t: QCheckBox(t) for t in ALL_TERMS}
        self._chosen_terms = {"k1", "k2"}             # the distortion terms ticked, kept while DLT-11 is chosen
        for t, cb in self.terms.items():
            cb.setChecked(False)
            cb.setEnabled(False)
            cb.setToolTip(f"lens distortion term {t} (only with the distortion model)")
            cb.toggled.connect(self._solver_changed)
        self.terms_note = QLabel("no lens distortion terms with DLT-11: choose the distortion model to use them")
        self.terms_note.setObjectName("termsNote")
        self.terms_note.setStyleSheet("color: #666;")
        self.model.currentIndexChanged.connect(self._solver_changed)
        self.solve_button = QPushButton("Solve")
        self.solve_button.setObjectName("solveButton")
        self.solve_button.clicked.connect(lambda: self.wiz.solve())
        self.reason = make_label(name="solveReason", style=BAD_STYLE)
        self.summary = make_label(name="solveSummary")
        self.table = QTableWidget(0, len(self.HEAD))
        self.table.setHorizontalHeaderLabels(list(self.HEAD))
        for k, tip in enumerate(self.HEAD_TIPS):
            self.table.horizontalHeaderItem(k).setToolTip(tip)
        hh = self.table.horizontalHeader()
        hh.setSectionResizeMode(QHeaderView.ResizeMode.ResizeToContents)      # headers are never cut
        hh.setStretchLastSection(True)
        self.table.verticalHeader().setVisible(False)
        self.table.verticalHeader().setDefaultSectionSize(20)
        self.table.setEditTriggers(QAbstractItemView.EditTrigger.NoEditTriggers)
        self.pose = make_label(name="solvePose")
        self.warnings = make_label(name="solveWarnings", style=WARN_STYLE)
        self.view = ImageView()
        self.obs = pg.ScatterPlotItem(pxMode=True, symbol="o", size=14, pen=pg.mkPen("#42d4f4", width=2),
                                      brush=None)
        self.proj = pg.ScatterPlotItem(pxMode=True, symbol="x", size=10, pen=pg.mkPen("#ff4040", width=2))
        self.worst = pg.ScatterPlotItem(pxMode=True, symbol="o", size=26, pen=pg.mkPen("#ffe119", width=3),
                                        brush=None)
        self.names: list[pg.TextItem] = []
        self.vectors = pg.PlotCurveItem(pen=pg.mkPen("#ff4040", width=1.5), connect="pairs")
        for z, it in ((3, self.obs), (4, self.proj), (5, self.worst), (4, self.vectors)):
            it.setZValue(z)
            self.view.viewbox.addItem(it)
        self.top = pg.PlotWidget()
        self.top.setAspectLocked(True)
        self.top.setTitle("top view of the frame and the camera")
        self.top.setLabel("bottom", "X (mm)")
        self.top.setLabel("left", "Y (mm)")
        self.top.setMinimumWidth(200)
        ctl = QHBoxLayout()
        ctl.addWidget(QLabel("model"))
        ctl.addWidget(self.model)
        for cb in self.terms.values():
            ctl.addWidget(cb)
        ctl.addWidget(self.terms_note)
        ctl.addStretch(1)
        ctl.addWidget(self.solve_button)
        grid = QGridLayout()
        grid.addWidget(self.view, 0, 0, 2, 1)
        grid.addWidget(self.table, 0, 1)
        grid.addWidget(self.top, 1, 1)
        grid.setColumnStretch(0, 1)
        grid.setColumnStretch(1, 1)
        grid.setRowStretch(0, 3)
        grid.setRowStretch(1, 2)
        lay = QVBoxLayout(self)
        lay.addLayout(ctl)
        lay.addWidget(self.reason)
        lay.addLayout(grid, 1)
        lay.addWidget(self.summary)
        lay.addWidget(self.pose)
        lay.addWidget(self.warnings)
        wiz.points.checked.connect(lambda _c: self.update_state())
        self._solver_changed()

    def solver(self) -> tuple[str, tuple[str, ...]]:
        if self.model.currentIndex() == 0:
            return "dlt11", ()
        return "distortion", tuple(t for t, cb in self.terms.items() if cb.isChecked())

    def _solver_changed(self, *_):
        distortion = self.model.currentIndex() == 1
        if distortion and not any(cb.isEnabled() for cb in self.terms.values()):
            for t, cb in self.terms.items():          # back from DLT-11: the terms chosen before
                cb.blockSignals(True)
                cb.setChecked(t in self._chosen_terms)
                cb.blockSignals(False)
        elif not distortion and any(cb.isEnabled() for cb in self.terms.values()):
            self._chosen_terms = {t for t, cb in self.terms.items() if cb.isChecked()}
            for cb in self.terms.values():            # DLT-11 has no distortion terms: none shown ticked
                cb.blockSignals(True)
                cb.setChecked(False)
                cb.blockSignals(False)
        for cb in self.terms.values():
            cb.setEnabled(distortion)
        self.terms_note.setVisible(not distortion)
        model, terms = self.solver()
        self.wiz.points.set_solver(model, terms)

    def update_state(self) -> None:
        c = self.wiz.points.check
        reason = c.reason
        model, terms = self.solver()
        if not reason and model == "distortion" and not terms:
            reason = "choose at least one distortion term (or the DLT-11 model)"
        if not reason and self.wiz.image is None:
            reason = "no calibration image"
        self.solve_button.setEnabled(not reason)
        self.reason.setText(f"Cannot solve yet: {reason}" if reason else "")
        self.reason.setVisible(bool(reason))
        if self.wiz.calibration is not None and not self.wiz.calibration_current:
            self.summary.setText("The inputs changed since the last solve: solve again.")
            self.summary.setStyleSheet(WARN_STYLE)
        self.completeChanged.emit()

    def initializePage(self) -> None:
        self.view.set_image(self.wiz.image)
        self.update_state()

    def isComplete(self) -> bool:
        return self.wiz.calibration is not None and self.wiz.calibration_current

    def show_result(self, cal: Calibration) -> None:
        self.view.set_image(self.wiz.image)
        n = len(cal.point_names)
        res = cal.residual_px
        loo = cal.loo
        worst = None
        if loo is not None and np.isfinite(loo.residual_px).any():
            worst = int(np.nanargmax(loo.residual_px))
        self.table.setRowCount(n)
        for i, name in enumerate(cal.point_names):
            du, dv = cal.residuals_uv[i]
            vals = [name, f"{du:.3f}", f"{dv:.3f}", f"{res[i]:.3f}",
                    f"{loo.residual_px[i]:.3f}" if loo is not None else "—",
                    f"{loo.rms_without_px[i]:.3f}" if loo is not None else "—"]
            for k, v in enumerate(vals):
                it = QTableWidgetItem(v)
                if k:
                    it.setTextAlignment(Qt.AlignmentFlag.AlignRight | Qt.AlignmentFlag.AlignVCenter)
                if i == worst:
                    it.setBackground(QColor("#f7e3a1"))
                    f = it.font()
                    f.setBold(True)
                    it.setFont(f)
                self.table.setItem(i, k, it)
        proj = cal.project(cal.xyz)
        self.obs.setData(pos=cal.uv)
        self.proj.setData(pos=proj)
        self.worst.setData(pos=cal.uv[[worst]] if worst is not None else [])
        gain = 10.0
        seg = np.empty((2 * n, 2))
        seg[0::2] = cal.uv
        seg[1::2] = cal.uv + gain * (proj - cal.uv)
        self.vectors.setData(seg[:, 0], seg[:, 1])
        for t in self.names:
            self.view.viewbox.removeItem(t)
        self.names = []
        for name, q in zip(cal.point_names, cal.uv):
            t = pg.TextItem(name, color="#ffe119" if worst is not None and name == cal.point_names[worst]
                            else "#dddddd", anchor=(-0.3, 1.2))
            t.setPos(float(q[0]), float(q[1]))
            t.setZValue(6)
            self.view.viewbox.addItem(t)
            self.names.append(t)
        lo = ""
        if loo is not None:
            if loo.reason:
                lo = f"; leave-one-out: {loo.reason}"
            elif worst is not None:
                lo = (f"; leave-one-out: mean {np.nanmean(loo.residual_px):.3f} px, worst "
                      f"'{cal.point_names[worst]}' {loo.residual_px[worst]:.3f} px (highlighted)")
        self.summary.setText(f"{cal.model_label}: RMS reprojection error {cal.rms_px:.4f} px over {n} points, "
                             f"condition {cal.condition:.3g}{lo}.  Residual vectors drawn ×{gain:g}.")
        self.summary.setStyleSheet("")
        p = cal.pose
        az = np.degrees(np.arctan2(p.rotation[2][1], p.rotation[2][0]))
        el = np.degrees(np.arcsin(np.clip(p.rotation[2][2], -1, 1)))
        self.pose.setText(
            "Camera at X {:.1f}, Y {:.1f}, Z {:.1f} {u}; looking along ({:.3f}, {:.3f}, {:.3f}) - azimuth "
            "{:.1f}°, elevation {:.1f}°; principal distance {:.1f} px, principal point ({:.1f}, {:.1f}) px."
            .format(*p.position, *p.rotation[2], az, el, p.principal_distance_px[0], *p.principal_point_px,
                    u=cal.units))
        self.warnings.setText("\n".join(f"⚠ {w}" for w in cal.warnings))
        self._draw_top(cal)
        self.update_state()

    def _draw_top(self, cal: Calibration) -> None:
        self.top.clear()
        self.top.setLabel("bottom", f"X ({cal.units})")
        self.top.setLabel("left", f"Y ({cal.units})")
        xyz, p = cal.xyz, cal.pose
        self.top.plot(xyz[:, 0], xyz[:, 1], pen=None, symbol="o", symbolSize=7, symbolBrush="#42d4f4")
        tol = 0.08 * max(float(np.ptp(xyz[:, 0])), float(np.ptp(xyz[:, 1])), 1e-9)
        groups: list[tuple[np.ndarray, list[str]]] = []         # points above one another share a label
        for name, q in zip(cal.point_names, xyz):
            for g in groups:
                if np.hypot(*(g[0] - q[:2])) <= tol:
                    g[1].append(name)
                    break
            else:
                groups.append((q[:2], [name]))
        for q, names in groups:
            t = pg.TextItem(", ".join(names), color="#aaaaaa", anchor=(0, 1))
            t.setPos(q[0], q[1])
            self.top.addItem(t)
        c = p.position
        axis = p.rotation[2][:2]
        reach = float(np.hypot(*(xyz[:, :2].mean(axis=0) - c[:2])))
        tip = c[:2] + axis / max(np.hypot(*axis), 1e-12) * reach * 0.6
        self.top.plot([c[0], tip[0]], [c[1], tip[1]], pen=pg.mkPen("#ffe119", width=2))
        self.top.plot([c[0]], [c[1]], pen=None, symbol="s", symbolSize=12, symbolBrush="#ffe119")
        t = pg.TextItem(cal.camera_name or "camera", color="#ffe119", anchor=(0.5, -0.3))
        t.setPos(c[0], c[1])
        self.top.addItem(t)
        pts = np.vstack([xyz[:, :2], c[:2]])                  # room for the labels at the edges
        lo, hi = pts.min(axis=0), pts.max(axis=0)
        pad = 0.12 * float(max(hi - lo)) + 1e-9
        self.top.setRange(xRange=(lo[0] - pad, hi[0] + pad), yRange=(lo[1] - pad, hi[1] + pad), padding=0)


# --------------------------------------------------------------------------- page 6
class SavePage(QWizardPage):
    def __init__(self, wiz: QWizard):
        super().__init__()
        self.wiz = wiz
        self.setTitle("Save the calibration")
        self.setSubTitle("A calibration JSON: the model, L1..L11, every point and residual, the image size "
                         "and the date it was made.")
        self.path = QLineEdit()
        self.path.setPlaceholderText("calibration JSON (optional when the project keeps it)")
        browse = QPushButton("Browse…")
        browse.clicked.connect(self._browse)
        save = QPushButton("Save")
        save.clicked.connect(self._save)
        self.info = make_label(name="saveInfo")
        self.trial = make_label(name="trialWarnings", style=WARN_STYLE)
        row = QHBoxLayout()
        row.addWidget(self.path, 1)
        row.addWidget(browse)
        row.addWidget(save)
        lay = QVBoxLayout(self)
        lay.addLayout(row)
        lay.addWidget(self.info)
        lay.addWidget(self.trial)
        lay.addStretch(1)

    def _browse(self) -> None:
        path, _ = QFileDialog.getSaveFileName(self, "Save calibration", self.path.text(), "JSON (*.json)")
        if path:
            self.path.setText(path)

    def _save(self) -> None:
        p = self.path.text().strip()
        if not p:
            self.info.setText("give a file name")
            return
        try:
            self.wiz.save(p)
        except (ArmcapError, OSError) as err:
            self.info.setText(str(err))
            self.info.setStyleSheet(BAD_STYLE)

    def initializePage(self) -> None:
        cal = self.wiz.calibration
        if cal is None:
            return
        self.info.setText(f"{cal.camera_name}: {cal.model_label}, RMS {cal.rms_px:.4f} px, image "
                          f"{cal.image_size[0]}×{cal.image_size[1]} px, made {cal.created}")
        self.info.setStyleSheet("")
        w = calibration_warnings_for_trial(cal, self.wiz.trial_video_size, self.wiz.trial_date) \
            if (self.wiz.trial_video_size or self.wiz.trial_date) else []
        self.trial.setText("\n".join(f"⚠ {x}" for x in w))


__all__ = ["SolvePage", "SavePage"]
