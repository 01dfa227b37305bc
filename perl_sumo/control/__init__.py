"""The controller: the vehicle model, the MPC's QP and its solver, the references it tracks and
the residual learners that correct its command."""
