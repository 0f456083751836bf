"""The comparison: an application beside the loop (``visionsync compare`` and ``consistency``).

It runs the loop of :mod:`visionsync.experiment` over columns of sensors and estimators, seeds and
counterfactual variants, and turns the runs into rows, rankings, causes, the headline, the
terminal table, ``report.html``, figures and videos. It imports the loop; the loop never imports
it (``tests/test_layers.py``).
"""
