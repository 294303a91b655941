"""The probabilistic MPC of Eq. (2) (Sec. II-B) with the ahead scheme of Sec. III-D.

* :mod:`eed.planner.losses` -- closed-form expected saturating losses ``-sum_j w_j exp(-|a_j - c_j^T x|)``
  (Eq. 21, 23) and their gradients; ``SaturatingLoss(weights, C, a)``.
* :mod:`eed.planner.pmpc` -- ``PMPC(model, PMPCOptions(...))``: ``plan(mu, S, loss, lo, hi)``,
  ``plan_ahead(mu_t, S_t, u_now, loss, lo, hi)`` -> ``PlanResult``; ``objective_numpy`` (readable).
* :mod:`eed.planner.fast` -- the compiled (numba) twin of the objective and its gradient.
"""
