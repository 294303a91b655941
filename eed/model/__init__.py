"""The dynamics model of Sec. II-A: LGM-FF (random Fourier features + Bayesian linear regression) and
the exact moment matching of Eq. (1).

* :mod:`eed.model.lgmff` -- ``LGMFF(n_frequencies, seed)``: ``fit``, ``update``, ``condition``,
  ``predict``, ``propagate``, ``to_dict`` / ``from_dict``; ``LGMFFArrays`` (the fitted raw-space arrays).
* :mod:`eed.model.moments` -- pure functions for the moments of features under a Gaussian input.
* :mod:`eed.model.transition` -- ``TransitionModel`` (delta targets by default): ``fit(X, U, X_next)``,
  ``step(mu, S, u)``, ``rollout(mu0, S0, U_seq)``; ``step_forward`` / ``step_backward`` (one step and
  its adjoint, the readable reference of the planner's reverse pass).
"""
