"""Full-body tracking by sequential variational MAP (Hua & Wu 2005, Section 6.1).

Every body part is a quadrangle in a 6-D affine space; neighbouring parts are
tied by Gaussian radial-basis potentials on their shared joint points; each
part's likelihood combines an edge cue along its sides and an appearance cue
learned from the first frame. Inference is :mod:`svmap` (SV-MAP, MFMC or
MiCT on the same network, likelihoods and sample budget).

Modules: :mod:`~walker.body_tracking.model` (parts, templates, states <->
points, joint angles), :mod:`~walker.body_tracking.likelihood` and
``_kernels`` (the cues, numba with NumPy twins),
:mod:`~walker.body_tracking.tracker` (:class:`BodyTracker`),
:mod:`~walker.body_tracking.refind` (the wide search for a lost limb or torso),
:mod:`~walker.body_tracking.init` (start from the walker pipeline or an
INIT.json), :mod:`~walker.body_tracking.scenes` (long rendered clips with
exact truth), :mod:`~walker.body_tracking.track` (``walker track-body``),
:mod:`~walker.body_tracking.evaluate` and :mod:`~walker.body_tracking.bench`.
See ``docs/body_tracking.md``.
"""
