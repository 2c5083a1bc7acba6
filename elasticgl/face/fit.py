"""Fitting control vectors from an example pair (docs/method.md E4, 4.9: 1.4 made a solve).

Given the 68 landmarks of a neutral face and of the same face with an expression,
:func:`fit` finds control vectors whose warp moves the neutral landmarks onto the
expressive ones, and writes them as a landmark-anchored preset (:mod:`elasticgl.face.presets`),
so the expression transfers to any other face.

The method, step by step (``docs/fit.md`` has the same in prose):

1. **Head motion.** A similarity ``S`` from the expressive landmarks onto the neutral ones
   is fitted robustly over all 68 landmarks (least median of squares, then Tukey's
   biweight: :func:`elasticgl.face.head_motion.estimate_head_motion`), so the points the
   expression moves do not drag it. The targets are ``S(expressive) - neutral``: a turned,
   moved or zoomed head is not "expression". Any similarity applied to the expressive
   landmarks therefore gives the same fit. ``aligned=True`` removes nothing.
2. **Canonical frame.** Everything is expressed in the neutral face's canonical frame,
   ``F = canonical_to_image(neutral)``: positions ``q_i = F^-1(neutral_i)``, motions
   ``m_i = F^-1(target_i - neutral_i)`` (vectors), lengths in IOD.
3. **Atoms.** A candidate vector ("atom") sits on a landmark with an isotropic sigma from
   :data:`SIGMA_SET` (or the one sigma given). Its displacement at landmark ``i`` is
   ``g_k(q_i) w_k`` with ``g_k = exp(-|q_i - q_k|^2 / (2 sigma_k^2))`` and
   ``w_k = d0_k u_k``: linear in the 2-vector ``w_k``. A *mirrored atom* ties a landmark's
   vector to its left-right twin's (``MIRROR_INDEX``) the way a preset's ``mirror = true``
   does (twin direction ``(-w_x, w_y)``), so its x columns are ``g_k - g_k'`` and its y
   columns ``g_k + g_k'``. The x and y components decouple into two linear problems that
   share the atom choice.
4. **Ridge least squares.** For a chosen set of atoms, ``w`` minimises
   ``sum_i |m_i - sum_k g_k(q_i) w_k|^2 + lambda sum_k c_k |w_k|^2`` in closed form (the
   normal equations plus ``lambda c_k`` on the diagonal; ``c_k`` is 2 for a mirrored atom,
   which places two vectors). Both terms are in IOD^2 and the columns are O(1), so
   ``lambda`` reads as "landmarks' worth": with ``lambda = 0.01`` a vector of strength
   ``w`` costs as much as missing one landmark by ``0.1 |w|``. It is also ``lambda / pi``
   times the Dirichlet energy of each vector's own field (``integral |grad(g w)|^2 =
   pi |w|^2`` for any sigma), so it favours neither narrow nor wide vectors.
5. **Selection.** ``lambda`` (from :data:`LAMBDA_GRID`) and, when not given, the number of
   vectors are chosen by leave-landmarks-out cross-validation: the landmarks are split into
   :data:`CV_FOLDS` interleaved folds, and each fold's motions are predicted by a greedy
   fit to the others (order-recursive matching pursuit: each step adds the atom whose
   ridge refit lowers the residual most per placed vector; a mirrored atom wins over a
   single one while its gain per vector is at least :data:`MIRROR_PREFERENCE` of the
   single's). The held-out RMS picks ``lambda``; the count is the smallest whose held-out
   RMS is within :data:`CV_TOLERANCE` of the best, up to :data:`MAX_AUTO_VECTORS`. The
   final fit on all landmarks then searches harder for that count: :data:`STARTS` greedy
   runs, each forced to begin with another of the best first atoms, stopping at the count
   or at :data:`RESIDUAL_FLOOR`; the :data:`REFINED` best get :data:`SWAP_PASSES` passes of
   single-atom exchanges and drop atoms while the residual stays under the floor. Single
   vectors at twin landmarks whose solutions mirror each other (within
   :data:`MIRROR_TOLERANCE`, at most :data:`MIRROR_COST` times the residual) are tied
   into one mirrored vector.
6. **Fold-free.** The Jacobian determinant of ``T(y) = y + d(y)`` is checked analytically
   on a canonical grid around the face (the landmarks' box plus two of the widest sigmas,
   spaced 0.4 of the narrowest); while it falls below :data:`MIN_JACOBIAN_DET` the
   ridge weight of the atoms that dominate the worst point is multiplied by 4 and the
   coefficients re-solved; if that does not reach the bound in :data:`MAX_SHRINK_ROUNDS`
   rounds, all strengths are scaled down by bisection.
7. **Preset.** Each atom becomes a ``[[vector]]`` anchored at its landmark (no offset),
   with ``angle`` in the canonical frame, ``sigma`` and ``d0 = |w|`` in IOD and
   ``mirror = true`` for mirrored atoms.

**The dense fit** (``samples`` given, :func:`fit_photos` with OpenCV): the rows of the least
squares are the 68 landmarks (weight :data:`LANDMARK_WEIGHT` each) and the optical-flow
samples of :mod:`elasticgl.face.flow` (weight: their forward-backward confidence), all
rescaled to weigh 68 in total, so the floors and ``lambda`` keep their meaning; the sites
are the landmarks plus a canonical grid (:data:`GRID_SPACING`), a grid site being its
nearest landmark plus an offset. The head motion the robust similarity left is an affine
field fitted jointly with the vectors: its columns are projected out of the ridge problem
(Frisch-Waugh-Lovell; it is not penalised), and its coefficients are read back from the
residual. :func:`fit_photos` drops a correction over :data:`MAX_CORRECTION`.

The code: `elasticgl.face.fit_solver` (steps 3-6 and the constants named above),
`elasticgl.face.fit_dense` (`fit`, `fit_photos`, `FitResult`) and
`elasticgl.face.fit_report` (`draw_report`); this module re-exports their public names.
"""

from __future__ import annotations

from elasticgl.face.fit_dense import (
    MOVING_FACTOR,
    MOVING_IOD,
    POSE_MIN_DEGREES,
    RIGID_LANDMARKS,
    FitResult,
    align_expressive,
    align_photo,
    fit,
    fit_photos,
    frontalised,
    remove_head_motion,
)
from elasticgl.face.fit_report import (
    draw_report,
)
from elasticgl.face.fit_solver import (
    AUTO_NOTE_PCT,
    BOTH,
    CV_FOLDS,
    CV_TOLERANCE,
    GRID_MARGIN,
    GRID_SPACING,
    LAMBDA_GRID,
    LANDMARK_WEIGHT,
    LOWER,
    MAX_AUTO_VECTORS,
    MAX_CORRECTION,
    MAX_SHRINK_ROUNDS,
    MAX_VECTORS,
    MIN_JACOBIAN_DET,
    MIRROR_COST,
    MIRROR_PREFERENCE,
    MIRROR_TOLERANCE,
    REACH,
    REFINED,
    RESIDUAL_FLOOR,
    SIDE_NAMES,
    SIGMA_SET,
    STARTS,
    SWAP_PASSES,
    UPPER,
)

__all__ = [
    "AUTO_NOTE_PCT",
    "BOTH",
    "CV_FOLDS",
    "CV_TOLERANCE",
    "GRID_MARGIN",
    "GRID_SPACING",
    "LAMBDA_GRID",
    "LANDMARK_WEIGHT",
    "LOWER",
    "MAX_AUTO_VECTORS",
    "MAX_CORRECTION",
    "MAX_SHRINK_ROUNDS",
    "MAX_VECTORS",
    "MIN_JACOBIAN_DET",
    "MIRROR_COST",
    "MIRROR_PREFERENCE",
    "MIRROR_TOLERANCE",
    "MOVING_FACTOR",
    "MOVING_IOD",
    "POSE_MIN_DEGREES",
    "REACH",
    "REFINED",
    "RESIDUAL_FLOOR",
    "RIGID_LANDMARKS",
    "SIDE_NAMES",
    "SIGMA_SET",
    "STARTS",
    "SWAP_PASSES",
    "UPPER",
    "FitResult",
    "align_expressive",
    "align_photo",
    "draw_report",
    "fit",
    "fit_photos",
    "frontalised",
    "remove_head_motion",
]
