"""Default hyper-parameters of the fitted compensators, shared by ``invcal fit`` and the studies."""

#: Weight decay of the networks that must also work off the grid (the hybrid's, ``pisigma_ridge``).
RIDGE = 0.1
#: Summing units and weight decay of the hybrid's network: it learns a small, smooth remainder, for
#: which 2 units with ridge 0.3 generalise between the grid's poses better than more units or less
#: decay (``results/sweep_workspace.md``, off-grid columns).
HYBRID_HIDDEN = 2
HYBRID_RIDGE = 0.3
