"""The explorer: a local web page to click through convention maps and runs (issue 14).

``hsc-verify explore`` (:func:`~hsc_verify.explore.server.explore_command`)
serves, on loopback by default, a page (``static/``: the maps of a mode, a
click's run with its plots, metrics and certificate, the simulated driver's
family and main deviations, two runs overlaid, the state in the URL) and the JSON API behind it:

- :mod:`~hsc_verify.explore.queries`: the query strings, checked with the
  command line's rules (a refusal is HTTP 400 with one line);
- :mod:`~hsc_verify.explore.workers`: the worker processes, each caching a
  mode's :class:`~hsc_verify.sim.setup.Setup`; a run's object is that of
  ``simulate --json`` (:func:`hsc_verify.api.simulate_json`);
- :mod:`~hsc_verify.explore.mapjobs`: maps in chunks, with progress;
- :mod:`~hsc_verify.explore.handler`: the routes, refusals and answers;
- :mod:`~hsc_verify.explore.limits`: the bounds of work and connections;
- :mod:`~hsc_verify.explore.guards`: the ``Host`` guard against DNS rebinding;
- :mod:`~hsc_verify.explore.server`: the HTTP server and the command.

The plots are drawn by Plotly.js, served from the installed ``plotly``
package: the page needs no network.
"""

from __future__ import annotations

__all__: list[str] = []
