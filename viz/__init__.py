"""Live browser view of the walker and its energy exchange (viser): see ``viz/README.md``.

``ViewFrame`` / ``Source`` in :mod:`viz.sources`, ``ViewerApp`` in :mod:`viz.app`, the learning
loop's entry point ``start_live_view`` in :mod:`viz.live`. Submodules import viser, MuJoCo and
playwright lazily where they can, so ``import viz`` stays cheap.
"""
