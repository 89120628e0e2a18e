"""Tracking accepted detections from frame to frame, between identifications.

    [identification of frame N (SURF, colour)] --verify(result)--> Tracker
    [every captured frame M] --step(frame)--> Tracker --TrackedFrame(M)--> overlays, readout

Identification runs at its own rate (8-9 Hz, 100-120 ms behind the image); the camera
delivers 25 frames a second. Each accepted detection becomes a *track*: its RANSAC
inlier points are followed from frame to frame by pyramidal Lucas-Kanade optical flow,
and a homography from the model crop to the frame is fitted per frame to the followed
points with outlier rejection, giving the outline, centre and angle at camera rate.

A track ends when

* fewer than ``min_inliers`` points survive the flow (its forward-backward check, its
  residual) and the homography's RANSAC: the object was covered or changed;
* its centre leaves the image;
* a re-detection disagrees: a later identification found the model ``agree_px`` or
  more away from where the track had it on that frame, or did not accept the model for
  ``max_misses`` identifications in a row.

A track is *verified* while the newest identification that included its model agreed
with it (within ``verified_max_age_s``), and *tracked* (flow alone) otherwise. Tracks are for showing: the pick and the
3-D position use identification results only (fresh SURF, colour, ECC), never a track.

References
----------
Bouguet, J.-Y., "Pyramidal implementation of the Lucas Kanade feature tracker",
Intel Corporation, 2000 (``cv2.calcOpticalFlowPyrLK``).
Kalal, Z., Mikolajczyk, K. and Matas, J., "Forward-backward error: automatic detection
of tracking failures", ICPR 2010 (the forward-backward check).
Hartley, R. and Zisserman, A., *Multiple View Geometry*, 2nd ed., sec. 4.7 (RANSAC
homography).
"""

from __future__ import annotations

import collections
import math
import threading
from dataclasses import dataclass

import cv2
import numpy as np

from services.vision.identify import in_plane_angle

__all__ = ["TrackedDetection", "TrackEnd", "TrackedFrame", "Tracker", "VERIFIED", "TRACKED"]

VERIFIED = "verified"
TRACKED = "tracked"

_LK_CRITERIA = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 30, 0.01)


@dataclass(frozen=True)
class TrackedDetection:
    """Where a track has its object on one frame.

    Attributes
    ----------
    model_name : str
    track_id : int
        Stays the same while the track lives.
    state : str
        ``"verified"`` (the newest identification of its model agreed) or ``"tracked"``.
    seq : int
        The frame this position is for.
    corners : (4, 2) float64
        The model crop's outline (TL, TR, BR, BL), pixels.
    centre : (2,) float64
        The model's object centre, pixels (x, y).
    angle_deg : float
        Direction of the model's x axis at the centre, as ``Detection.angle_deg``.
    homography : (3, 3) float64
        Model-crop pixels to frame pixels.
    inliers : int
        Points that followed the flow and fit the homography on this frame.
    verified_seq : int
        The frame of the last identification that agreed with the track.
    verified_at : float
        That frame's timestamp (s, the Frame's clock).
    """

    model_name: str
    track_id: int
    state: str
    seq: int
    corners: np.ndarray
    centre: np.ndarray
    angle_deg: float
    homography: np.ndarray
    inliers: int
    verified_seq: int
    verified_at: float

    @property
    def verified(self) -> bool:
        return self.state == VERIFIED


@dataclass(frozen=True)
class TrackEnd:
    """A track that ended on frame ``seq``, and why (``reason`` is one line)."""

    model_name: str
    track_id: int
    seq: int
    reason: str


@dataclass(frozen=True)
class TrackedFrame:
    """Every live track on one frame, and the tracks that ended on it."""

    seq: int
    timestamp: float
    tracks: tuple[TrackedDetection, ...]
    ended: tuple[TrackEnd, ...] = ()

    def for_model(self, name: str) -> tuple[TrackedDetection, ...]:
        return tuple(t for t in self.tracks if t.model_name == name)


class _Track:
    def __init__(self, track_id: int, model_name: str, model_corners: np.ndarray,
                 model_centre: np.ndarray) -> None:
        self.id = track_id
        self.model_name = model_name
        self.model_corners = model_corners   # (4, 2) crop outline
        self.model_centre = model_centre     # (2,)
        self.model_pts = np.zeros((0, 2), np.float32)
        self.pts = np.zeros((0, 2), np.float32)
        self.hom = np.eye(3)
        self.misses = 0
        self.verified_seq = -1
        self.verified_at = 0.0
        self.centres: collections.OrderedDict[int, np.ndarray] = collections.OrderedDict()

    def centre_at(self, hom: np.ndarray) -> np.ndarray:
        return _apply(hom, self.model_centre.reshape(1, 2))[0]


def _apply(hom: np.ndarray, pts: np.ndarray) -> np.ndarray:
    return cv2.perspectiveTransform(np.asarray(pts, np.float64).reshape(-1, 1, 2),
                                    hom).reshape(-1, 2)


class Tracker:
    """Follows accepted detections between identifications (see the module text).

    Parameters
    ----------
    min_inliers : int, keyword-only
        A track with fewer points on the homography than this ends.
    max_points : int, keyword-only
        Inliers of a detection followed at most (spread over the object): the flow's
        cost grows with them, the homography's accuracy hardly beyond a few dozen.
    win_px : int, keyword-only
        Lucas-Kanade window side, pixels.
    levels : int, keyword-only
        Pyramid levels above the image (3: motions up to about 60 px between frames).
    fb_max_px : float, keyword-only
        Largest forward-backward error of a followed point, pixels.
    max_residual : float, keyword-only
        Largest mean absolute grey difference between a point's windows in the two
        frames (``calcOpticalFlowPyrLK``'s error): a covered point changes appearance.
    ransac_px : float, keyword-only
        Reprojection threshold of the per-frame homography, pixels.
    agree_px : float, keyword-only
        A re-detection whose centre is this far or more from the track's on that frame
        disagrees, and ends the track.
    max_misses : int, keyword-only
        Identifications in a row that include the model but do not accept it, before
        the track ends.
    history : int, keyword-only
        Frames kept (grey images, track centres) for verifications that arrive late.
    verified_max_age_s : float, keyword-only
        A track whose last agreeing identification is older than this is shown as
        tracked even without a miss (identification paused or slow).

    Notes
    -----
    :meth:`step` runs in one thread (the capture thread); :meth:`verify`,
    :meth:`state`, :meth:`latest` and :meth:`clear` are safe from any thread.
    """

    def __init__(self, *, min_inliers: int = 8, max_points: int = 40, win_px: int = 15,
                 levels: int = 3,
                 fb_max_px: float = 1.0, max_residual: float = 14.0, ransac_px: float = 2.0,
                 agree_px: float = 8.0, max_misses: int = 2, history: int = 40,
                 verified_max_age_s: float = 1.0) -> None:
        if int(min_inliers) < 4:
            raise ValueError(f"min_inliers must be >= 4 (a homography), got {min_inliers!r}")
        for name, v in (("fb_max_px", fb_max_px), ("max_residual", max_residual),
                        ("ransac_px", ransac_px), ("agree_px", agree_px),
                        ("verified_max_age_s", verified_max_age_s)):
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be a positive number, got {v!r}")
        if int(max_misses) < 1 or int(history) < 2 or int(win_px) < 5 or int(levels) < 0:
            raise ValueError(f"max_misses >= 1, history >= 2, win_px >= 5, levels >= 0; got "
                             f"{max_misses!r}, {history!r}, {win_px!r}, {levels!r}")
        self.min_inliers = int(min_inliers)
        self.max_points = max(int(max_points), self.min_inliers)
        self.win = (int(win_px), int(win_px))
        self.levels = int(levels)
        self.fb_max_px = float(fb_max_px)
        self.max_residual = float(max_residual)
        self.ransac_px = float(ransac_px)
        self.agree_px = float(agree_px)
        self.max_misses = int(max_misses)
        self.history = int(history)
        self.verified_max_age_s = float(verified_max_age_s)
        self._lock = threading.Lock()
        self._pending: list = []       # VisionResults waiting for the capture thread
        self._states: collections.OrderedDict[int, TrackedFrame] = collections.OrderedDict()
        self._grays: collections.OrderedDict[int, np.ndarray] = collections.OrderedDict()
        self._tracks: list[_Track] = []
        self._prev: tuple[int, np.ndarray] | None = None   # (seq, grey) of the last step
        self._next_id = 1
        self._clear = False

    # --- any thread ---------------------------------------------------------------------
    def verify(self, result) -> None:
        """Hand over an identification result (``VisionResult``: ``frame``, ``models``,
        ``identification``); it is applied on the next :meth:`step`."""
        with self._lock:
            self._pending.append(result)

    def state(self, seq: int) -> TrackedFrame | None:
        """The tracks on frame ``seq``, if that frame was stepped and is still kept."""
        with self._lock:
            return self._states.get(seq)

    def latest(self) -> TrackedFrame | None:
        with self._lock:
            return next(reversed(self._states.values()), None)

    def clear(self) -> None:
        """End every track on the next step (e.g. the model set changed)."""
        with self._lock:
            self._clear = True
            self._pending.clear()

    # --- the capture thread -------------------------------------------------------------
    def step(self, frame) -> TrackedFrame:
        """Follow every track into ``frame`` (a Frame: ``image`` BGR, ``seq``,
        ``timestamp``), apply the verifications handed over since, and keep the result
        for :meth:`state`."""
        image = frame.image
        gray = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY) if image.ndim == 3 else image
        seq = int(frame.seq)
        with self._lock:
            pending, self._pending = self._pending, []
            clear, self._clear = self._clear, False
        ended: list[TrackEnd] = []
        if clear:
            ended += [TrackEnd(t.model_name, t.id, seq, "cleared") for t in self._tracks]
            self._tracks = []
        self._grays[seq] = gray
        while len(self._grays) > self.history:
            self._grays.popitem(last=False)
        prev = self._prev
        self._prev = (seq, gray)
        if prev is not None and prev[1].shape != gray.shape:   # another camera or size
            ended += [TrackEnd(t.model_name, t.id, seq, "the image size changed")
                      for t in self._tracks]
            self._tracks, prev = [], None
            self._grays = collections.OrderedDict([(seq, gray)])
        if prev is not None and self._tracks:
            # one flow call for every track's points: the pyramids are built once
            pts, ok = self._flow(prev[1], gray, np.vstack([t.pts for t in self._tracks]))
            start = 0
            for t in list(self._tracks):
                end = start + len(t.pts)
                why = self._follow(t, pts[start:end], ok[start:end], gray.shape)
                start = end
                if why:
                    self._tracks.remove(t)
                    ended.append(TrackEnd(t.model_name, t.id, seq, why))
        for result in pending:
            ended += self._apply_verification(result, seq, gray)
        out = []
        for t in self._tracks:
            t.centres[seq] = t.centre_at(t.hom)
            while len(t.centres) > self.history:
                t.centres.popitem(last=False)
            out.append(self._public(t, seq, float(frame.timestamp)))
        state = TrackedFrame(seq, float(frame.timestamp), tuple(out), tuple(ended))
        with self._lock:
            self._states[seq] = state
            while len(self._states) > self.history:
                self._states.popitem(last=False)
        return state

    def _flow(self, img0, img1, pts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Points followed from grey image 0 to 1, and which passed the checks."""
        p0 = pts.reshape(-1, 1, 2).astype(np.float32)
        p1, st, err = cv2.calcOpticalFlowPyrLK(img0, img1, p0, None, winSize=self.win,
                                               maxLevel=self.levels, criteria=_LK_CRITERIA)
        if p1 is None:
            return pts, np.zeros(len(pts), bool)
        back, st_b, _ = cv2.calcOpticalFlowPyrLK(img1, img0, p1, None, winSize=self.win,
                                                 maxLevel=self.levels, criteria=_LK_CRITERIA)
        fb = np.linalg.norm(back.reshape(-1, 2) - p0.reshape(-1, 2), axis=1)
        ok = (st.ravel() == 1) & (st_b.ravel() == 1) & (fb < self.fb_max_px) \
            & (err.ravel() < self.max_residual)
        return p1.reshape(-1, 2), ok

    def _fit(self, model_pts: np.ndarray, pts: np.ndarray):
        """Homography model -> frame from the followed points, and its inlier mask."""
        if len(pts) < self.min_inliers:
            return None, None
        hom, mask = cv2.findHomography(model_pts, pts, cv2.RANSAC, self.ransac_px,
                                       maxIters=500, confidence=0.995)
        if hom is None or mask is None or not np.all(np.isfinite(hom)):
            return None, None
        return hom, mask.ravel().astype(bool)

    def _follow(self, t: _Track, pts: np.ndarray, ok: np.ndarray, shape) -> str:
        """Move ``t`` to its followed points; a reason when it ends, else ''."""
        n_flow = int(ok.sum())
        hom, inl = self._fit(t.model_pts[ok], pts[ok])
        n_in = 0 if inl is None else int(inl.sum())
        if hom is None or n_in < self.min_inliers:
            return (f"few flow inliers ({n_in} on the homography, {n_flow} of {len(t.pts)} "
                    f"points followed; < {self.min_inliers})")
        t.model_pts, t.pts, t.hom = t.model_pts[ok][inl], pts[ok][inl], hom
        c = t.centre_at(hom)
        h, w = shape
        if not (0 <= c[0] <= w - 1 and 0 <= c[1] <= h - 1):
            return f"left the image (centre {c[0]:.0f}, {c[1]:.0f})"
        return ""

    def _seed_points(self, det) -> tuple[np.ndarray, np.ndarray]:
        """An accepted detection's inliers (model, frame N), at most ``max_points``."""
        mask = np.asarray(det.inlier_mask, bool)
        mp = np.asarray(det.model_points, np.float32)[mask]
        fp = np.asarray(det.frame_points, np.float32)[mask]
        if len(fp) > self.max_points:   # an even spread over the inliers, by x then y
            order = np.lexsort((fp[:, 1], fp[:, 0]))
            keep = order[np.linspace(0, len(fp) - 1, self.max_points).round().astype(int)]
            mp, fp = mp[keep], fp[keep]
        return mp, fp

    def _seeds(self, dets, gray0: np.ndarray, gray1: np.ndarray | None) -> list:
        """Each detection of frame N followed into the current frame (directly, N -> now,
        in one flow call): (model points, points, homography) or None when too few
        follow."""
        parts = [self._seed_points(d) for d in dets]
        if not parts:
            return []
        fp_all = np.vstack([fp for _, fp in parts])
        if gray1 is None:   # the detections' frame is the current one
            pts_all, ok_all = fp_all, np.ones(len(fp_all), bool)
        else:
            pts_all, ok_all = self._flow(gray0, gray1, fp_all)
        out, start = [], 0
        for mp, fp in parts:
            end = start + len(fp)
            pts, ok = pts_all[start:end], ok_all[start:end]
            start = end
            hom, inl = self._fit(mp[ok], pts[ok])
            out.append(None if hom is None or int(inl.sum()) < self.min_inliers
                       else (mp[ok][inl], pts[ok][inl], hom))
        return out

    def _apply_verification(self, result, seq: int, gray: np.ndarray) -> list[TrackEnd]:
        frame = result.frame
        n = int(frame.seq)
        ident = result.identification
        models = {m.name for m in result.models}
        ended: list[TrackEnd] = []
        gray0 = self._grays.get(n)
        if gray0 is None and n != seq:
            img = frame.image
            gray0 = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY) if img.ndim == 3 else img
        if n != seq and gray0.shape != gray.shape:
            return []   # identified on an image of another size: nothing to follow
        gray1 = None if n == seq else gray
        accepted = [d for d in ident.detections if d.accepted and d.centre is not None
                    and d.homography is not None]
        matched: set[int] = set()
        for d, seeded in zip(accepted, self._seeds(accepted, gray0, gray1), strict=True):
            # the live track of this model that had its object nearest this centre on frame N
            best, best_dist = None, math.inf
            for t in self._tracks:
                if t.model_name != d.model_name or t.id in matched:
                    continue
                c = t.centres.get(n)
                if c is None:
                    c = t.centre_at(t.hom)
                dist = float(np.hypot(*(np.asarray(d.centre, float) - c)))
                if dist < best_dist:
                    best, best_dist = t, dist
            if best is not None and best_dist < self.agree_px:
                matched.add(best.id)
                if seeded is not None:
                    best.model_pts, best.pts, best.hom = seeded
                best.misses = 0
                best.verified_seq, best.verified_at = n, float(frame.timestamp)
                continue
            if seeded is None:
                continue
            t = _Track(self._next_id, d.model_name, _model_corners(d), _model_centre(d))
            self._next_id += 1
            t.model_pts, t.pts, t.hom = seeded
            t.verified_seq, t.verified_at = n, float(frame.timestamp)
            matched.add(t.id)
            self._tracks.append(t)
        for t in list(self._tracks):
            if t.id in matched or t.model_name not in models:
                continue
            others = [d for d in accepted if d.model_name == t.model_name]
            c = t.centres.get(n)
            if others and c is not None:
                dist = min(float(np.hypot(*(np.asarray(d.centre, float) - c))) for d in others)
                why = f"re-detection disagrees ({dist:.0f} px away on frame {n})"
            else:
                t.misses += 1
                if t.misses < self.max_misses:
                    continue
                why = f"not re-detected in {t.misses} identifications"
            self._tracks.remove(t)
            ended.append(TrackEnd(t.model_name, t.id, seq, why))
        return ended

    def _public(self, t: _Track, seq: int, now: float) -> TrackedDetection:
        corners = _apply(t.hom, t.model_corners)
        centre = t.centre_at(t.hom)
        hom = t.hom.copy()
        for a in (corners, centre, hom):
            a.setflags(write=False)
        fresh = now - t.verified_at <= self.verified_max_age_s
        state = VERIFIED if t.misses == 0 and fresh else TRACKED
        return TrackedDetection(t.model_name, t.id, state, seq, corners, centre,
                                in_plane_angle(hom, t.model_centre), hom, len(t.pts),
                                t.verified_seq, t.verified_at)


def _model_corners(det) -> np.ndarray:
    """The crop's outline in crop pixels, from the detection's outline and homography."""
    return _apply(np.linalg.inv(np.asarray(det.homography, float)), det.corners)


def _model_centre(det) -> np.ndarray:
    return _apply(np.linalg.inv(np.asarray(det.homography, float)),
                  np.asarray(det.centre, float).reshape(1, 2))[0]
