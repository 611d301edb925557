"""
The paper's design studies and the Monte Carlo robustness campaign, on the
in-process lockstep loop (:mod:`microflu_experiments.inprocess`).

* :mod:`.runs`: one closed-loop run of the in-process loop, analysed;
* :mod:`.studies`: the cases of the paper's observer, horizon, alpha and
  constraint studies, their metrics and the claims they check;
* :mod:`.figures`: each study's figure in the paper's layout;
* :mod:`.report`: the Markdown report beside the paper's captions;
* :mod:`.rigs`, :mod:`.montecarlo`: random rigs around the bench and the
  campaign over them (all cores, resumable, reproducible per seed);
* :mod:`.cli`: ``python -m microflu_experiments.paper.cli paper|montecarlo``.

No rclpy: the node graph is only started (as processes, through
``run_experiments``) for the check that it gives the in-process result.
"""
