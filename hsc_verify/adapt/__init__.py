"""Intent adaptation (adaptation.md): policies, the Gymnasium environment, DDPG.

- :mod:`~hsc_verify.adapt.policies`: the ``fixed``, ``rule``, ``ddpg``, ``bisection``,
  ``infer`` policies and the ``clairvoyant`` reference (reads w_HR; not deployable);
- :mod:`~hsc_verify.adapt.env`: :class:`~hsc_verify.adapt.env.AdaptationEnv`;
- :mod:`~hsc_verify.adapt.checkpoint`: safetensors weights plus a JSON sidecar;
- :mod:`~hsc_verify.adapt.ddpg`: networks, noise, replay buffer, agent, policy files;
- :mod:`~hsc_verify.adapt.train`: the training loop; its resumable state
  (:mod:`~hsc_verify.adapt.train_state`), greedy validation
  (:mod:`~hsc_verify.adapt.validation`), log (:mod:`~hsc_verify.adapt.training_log`)
  and stop signals (:mod:`~hsc_verify.adapt.stopping`);
- :mod:`~hsc_verify.adapt.resume`: the checks of a resumable state before it is restored.

Nothing is imported here, so that ``import hsc_verify.adapt.policies`` does
not pull in torch; the learning curve is drawn in :mod:`hsc_verify.reports.plots`.
"""
