"""SURF (Speeded-Up Robust Features), implemented from the paper, as a drop-in for
OpenCV's ``cv2.xfeatures2d.SURF`` (which PyPI's OpenCV builds leave out as "nonfree").

Reference: H. Bay, A. Ess, T. Tuytelaars, L. Van Gool, "Speeded-Up Robust Features
(SURF)", Computer Vision and Image Understanding 110(3), 2008 (CVIU); first published as
H. Bay, T. Tuytelaars, L. Van Gool, "SURF: Speeded Up Robust Features", ECCV 2006.
Section numbers below refer to the CVIU paper.

Only numpy and OpenCV primitives are used (``cv2.sepFilter2D`` for the separable box
filters, ``cv2.dilate``, ``cv2.remap``, ``cv2.resize``, ``cv2.phase`` ...); every step
is a whole-image or all-keypoints-at-once vectorised pass, never a per-keypoint Python
loop. Scratch arrays are kept per ``Surf`` instance and thread and reused between calls:
fresh multi-megabyte arrays cost page faults that, measured, nearly double the run time.

Conventions (chosen to match OpenCV's SURF so its users need not re-tune):

* Responses are computed on 0-255 intensities; each box sum is divided by that box's
  own area (as OpenCV does; the paper, §3.3, normalises "with respect to the mask
  size") and the detector response is ``det = Dxx*Dyy - (0.9*Dxy)**2`` (§3.2, eq. (4)).
  ``hessian_threshold`` is compared with that ``det``, so a threshold means what it
  means to OpenCV's SURF (at 400 a 640x480 photo gives some 1000-2500 keypoints).
  Note: per-box normalisation weights Dxy by ``(2*l0 - 1) / l0`` relative to the paper's
  single mask-size factor; we follow OpenCV for threshold compatibility.
* Scale space as OpenCV's parameters mean it: octave ``o`` (0-based) evaluates
  ``n_octave_layers + 2`` filters of side ``L = (9 + 6*k) * 2**o``, ``k = 0 ...
  n_octave_layers + 1``, sampled every ``2**o`` pixels; maxima are sought in the inner
  ``n_octave_layers`` layers (§3.3).
* ``KeyPoint.size`` is the (interpolated) filter side ``L`` - as in OpenCV's SURF - so
  the keypoint's scale is ``s = 1.2 * size / 9`` (§3.3: a 9x9 filter has ``s = 1.2``)
  and its circle (diameter ``size = 7.5 s``) is what ``cv2.KeyPoint.overlap`` compares.
* ``KeyPoint.angle`` is the dominant orientation in degrees in ``[0, 360)``, measured in
  image coordinates (x right, y down), i.e. ``atan2(sum dy, sum dx)``; upright
  (U-SURF) keypoints get ``angle = 0.0``.
* ``KeyPoint.response`` is the Hessian determinant at the detected sample,
  ``KeyPoint.octave`` the octave index, ``KeyPoint.class_id`` the sign of the
  Laplacian (trace of the Hessian, §4.3): ``+1`` for a dark blob on a bright background,
  ``-1`` for a bright blob on a dark one.
* Descriptors are float32 ``(N, 64)`` (``(N, 128)`` extended), each row of unit L2 norm
  (a row stays zero only if every Haar response in its window is zero). With no
  keypoints an empty ``(0, 64)`` / ``(0, 128)`` float32 array is returned, where
  OpenCV returns ``None``.
"""

from __future__ import annotations

from ._surf import Surf

__all__ = ["Surf"]
