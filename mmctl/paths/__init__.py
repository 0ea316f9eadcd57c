"""Closed parametric paths :math:`\\sigma : S^1 \\to \\mathbb{R}^2` and the closest-point map.

Every curve is parametrized over :math:`\\lambda \\in S^1 = [0, 2\\pi)` (period
:math:`2\\pi`), is closed, regular (:math:`\\sigma' \\neq 0`) and simple (no
self-intersection), Eq. (3.3), Sec. 3.1.1.  The constructors check all of it and raise
:class:`~mmctl.errors.MmctlInputError` naming the offending ``path.<key>``.

Curves
------
* :class:`Circle` -- Eq. (3.24), implicit function (3.25), closed-form projection (3.26);
* :class:`Ellipse` -- Eq. (3.27), implicit function (3.28), numeric projection;
* :class:`FourierCurve` -- a trigonometric polynomial, the "analytic" curve of a scenario;
* :class:`ParametricCurve` -- Python callables (notebooks), checked by finite differences;
* :class:`SplineCurve` -- a periodic cubic spline through waypoints (list or CSV file).

Geometry (all on :class:`ClosedCurve`): signed curvature, Eq. (3.34); centre of
curvature, Eq. (3.35); osculating circle, Eqs. (3.36)-(3.37); outward normal, signed
distance, orientation, arc length, strict convexity; and the closest-point projection
:math:`\\varpi`, Eq. (3.7), returned as a :class:`Projection`.

Shapes are batch first: ``lam`` has shape ``(...)``, points ``(..., 2)``, Hessians
``(..., 2, 2)``; nothing is squeezed.

Notes
-----
Signs (ERRATA 6, 7 and "extraction damage"), each re-derived and tested numerically:

* signed curvature :math:`\\kappa = (\\sigma_1'\\sigma_2'' - \\sigma_2'\\sigma_1'')/\\|\\sigma'\\|^3`,
  positive on a counter-clockwise convex curve (the printed (3.34) has the opposite sign);
* centre of curvature :math:`\\epsilon = \\sigma + \\kappa^{-1} R\\, \\sigma'/\\|\\sigma'\\|`
  with the rotation :math:`R = [[0, -1], [1, 0]]` (the printed (3.35) has a reflection);
  this formula holds for either orientation;
* circle: :math:`s(y) = \\|y - c\\| - r` (3.25); ellipse: :math:`s = x'^2/a^2 + y'^2/b^2 - 1` (3.28);
* outward normal :math:`n = -o\\, R\\, \\sigma'/\\|\\sigma'\\|` with :math:`o` the orientation
  (+1 counter-clockwise); signed distance positive outside.

Modules
-------
* :mod:`mmctl.paths.base` -- :class:`ClosedCurve`: checks and geometry;
* :mod:`mmctl.paths.projection` -- :class:`Projection` and the projection engine;
* :mod:`mmctl.paths.circle`, :mod:`~mmctl.paths.ellipse`, :mod:`~mmctl.paths.fourier`,
  :mod:`~mmctl.paths.parametric`, :mod:`~mmctl.paths.spline` -- one shape each.
"""

from mmctl.paths._support import TWO_PI, wrap_to_period
from mmctl.paths.base import CONVEXITY_RTOL, ClosedCurve
from mmctl.paths.circle import Circle
from mmctl.paths.ellipse import Ellipse
from mmctl.paths.fourier import FourierCurve
from mmctl.paths.parametric import ParametricCurve
from mmctl.paths.projection import Projection
from mmctl.paths.spline import SplineCurve

__all__ = [
    "TWO_PI",
    "CONVEXITY_RTOL",
    "wrap_to_period",
    "Projection",
    "ClosedCurve",
    "Circle",
    "Ellipse",
    "FourierCurve",
    "ParametricCurve",
    "SplineCurve",
]
