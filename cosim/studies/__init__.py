"""Studies and campaigns: metrics of a run, step-size / integrator / coupling studies, controller comparisons, Monte-Carlo campaigns, and the plots."""
