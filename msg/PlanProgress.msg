# Progress of a running solve, published from the solver's per-iteration callback.

# request_id of the PlanRequest being solved.
string request_id
# Solver iteration number (IPOPT iteration count, from 0).
uint32 iteration
# Current objective value J (eq. 17), in the request's length unit.
float64 objective
# Current constraint violation (IPOPT inf_pr, max-norm of the equality residuals).
float64 constraint_violation
# Wall-clock time since the solve started [s].
float64 elapsed
