"""Sub-pixel refinement of a detection by direct image alignment (ECC).

SURF keypoints locate an object to a few tenths of a pixel each, and a homography
from a dozen inliers on a small, noisy object inherits that: about 0.3–0.5 px at the
centre. The two-view position divides by the disparity, so at 600 mm depth with a
40 mm baseline (a disparity near 55 px) that alone is ~1 % of Z. Aligning the model
crop to the frame by maximising the enhanced correlation coefficient (Evangelidis &
Psarakis, "Parametric image alignment using enhanced correlation coefficient
maximization", IEEE TPAMI 30(10), 2008) uses every pixel of the object, not a dozen
points, and is invariant to gain and offset of the intensities.

Used for measurement views (the pick's two views, the accuracy experiment), not on
every live frame.
"""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np

from services.vision.identify import in_plane_angle
from services.vision.results import Detection

__all__ = ["refine_detection", "RefineResult"]


@dataclasses.dataclass(frozen=True)
class RefineResult:
    """The refined detection and what the refinement did.

    Attributes
    ----------
    detection : Detection
        With refined homography, corners, centre and angle; the input when not refined.
    refined : bool
        False when ECC did not converge or moved the centre implausibly far.
    correlation : float
        ECC's final correlation coefficient (1 = perfect), nan when not refined.
    shift_px : float
        How far the centre moved, pixels.
    """

    detection: Detection
    refined: bool
    correlation: float
    shift_px: float


def _grey_f32(image: np.ndarray) -> np.ndarray:
    if image.ndim == 3:
        image = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    return image.astype(np.float32)


def refine_detection(frame: np.ndarray, crop: np.ndarray, detection: Detection, *,
                     iterations: int = 60, eps: float = 1e-5, max_shift_px: float = 3.0,
                     smoothing: int = 3, inset: float = 0.15,
                     centre_px=None) -> RefineResult:
    """Refine ``detection``'s homography by ECC alignment of the model crop to the frame.

    Parameters
    ----------
    frame : (H, W, 3) uint8 BGR or (H, W) uint8
        The frame the detection was found in.
    crop : (h, w, 3) uint8 BGR or (h, w) uint8
        The model's crop (the homography maps its pixels to the frame).
    detection : Detection
        An accepted detection with a homography.
    iterations, eps : keyword-only
        ECC's stopping criteria.
    max_shift_px : float, keyword-only
        A refinement that moves the centre farther than this is not trusted (ECC
        slid to another optimum) and the input is returned.
    smoothing : int, keyword-only
        Gaussian kernel size ECC applies to both images (odd, >= 1).
    inset : float, keyword-only
        Fraction of the crop's width and height left out on each side. The border of
        an operator's box holds table and the object's sides, which shift against its
        top by parallax between views and would bias the alignment.
    centre_px : (x, y), optional, keyword-only
        The object's centre in crop pixels (``Model.centre_px``), the point the refined
        centre is taken at, as the identifier does; the crop's centre when omitted.

    Returns
    -------
    RefineResult

    Raises
    ------
    ValueError
        When the detection carries no homography or the images are not uint8 images.
    """
    for name, img in (("frame", frame), ("crop", crop)):
        if not isinstance(img, np.ndarray) or img.dtype != np.uint8 or img.ndim not in (2, 3):
            raise ValueError(f"{name} must be a uint8 (H, W) or (H, W, 3) image, got "
                             f"{getattr(img, 'dtype', type(img).__name__)} "
                             f"{getattr(img, 'shape', '')}")
    if detection.homography is None or detection.centre is None:
        raise ValueError(f"detection of {detection.model_name!r} has no homography to refine "
                         f"({detection.detail})")
    if getattr(detection, "method", "features") == "shape":
        # a texture-poor object: nothing inside its outline for ECC to align (it slides
        # on the flat colour); its outline fit is the measurement
        return RefineResult(detection, False, float("nan"), 0.0)
    if not 0.0 <= inset < 0.4:
        raise ValueError(f"inset must be in [0, 0.4), got {inset!r}")
    h, w = crop.shape[:2]
    mx, my = int(round(w * inset)), int(round(h * inset))
    # the template is the inner crop; its pixel (u, v) is crop pixel (u + mx, v + my)
    shift_in = np.array([[1.0, 0.0, mx], [0.0, 1.0, my], [0.0, 0.0, 1.0]])
    h0 = np.asarray(detection.homography, dtype=np.float64) @ shift_in
    warp = (h0 / h0[2, 2]).astype(np.float32)
    template, target = _grey_f32(crop[my:h - my, mx:w - mx]), _grey_f32(frame)
    criteria = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, int(iterations), float(eps))
    try:
        rho, warp = cv2.findTransformECC(template, target, warp, cv2.MOTION_HOMOGRAPHY,
                                         criteria, None, int(smoothing))
    except cv2.error:
        return RefineResult(detection, False, float("nan"), 0.0)
    hom = warp.astype(np.float64) @ np.linalg.inv(shift_in)
    if not np.all(np.isfinite(hom)):
        return RefineResult(detection, False, float("nan"), 0.0)
    model_centre = (np.array([(w - 1) / 2.0, (h - 1) / 2.0]) if centre_px is None
                    else np.asarray(centre_px, dtype=np.float64).reshape(2))
    centre = cv2.perspectiveTransform(model_centre.reshape(1, 1, 2), hom).reshape(2)
    shift = float(np.linalg.norm(centre - detection.centre))
    if shift > max_shift_px:
        return RefineResult(detection, False, float(rho), shift)
    edges = np.array([[-0.5, -0.5], [w - 0.5, -0.5], [w - 0.5, h - 0.5], [-0.5, h - 0.5]])
    corners = cv2.perspectiveTransform(edges.reshape(1, 4, 2), hom).reshape(4, 2)
    refined = dataclasses.replace(
        detection, homography=hom, centre=centre, corners=corners,
        angle_deg=in_plane_angle(hom, model_centre),
        detail=f"{detection.detail}; ECC-refined (rho {rho:.3f}, moved {shift:.2f} px)")
    return RefineResult(refined, True, float(rho), shift)
