# One agent's decision and its diagnostics. Published by each agent on /<agent>/risk.
# No agent subscribes to another agent's RiskState: it is for people, bags and reports.
uint8 STATUS_OPTIMAL=0
uint8 STATUS_RELAXED=1
uint8 STATUS_STALE=2
uint8 STATUS_RELAXED_ALL=3

# header.stamp is the stamp of the observation this decision answers.
std_msgs/Header header
string name
# Aggregated risk R_i of this agent, as it evaluates it.
float64 risk
# The neighbours in this agent's interaction neighbourhood, with the risk R_j it
# evaluated for each and its own responsibility share w_ij towards each (same order).
string[] neighbour_ids
float64[] neighbour_risks
float64[] neighbour_shares
# For each neighbour (same order): the pair's bound b_ij (m^2/s) as this agent
# evaluated it, and the right-hand side of its own row -2 d_ij^T u_i <= allowance
# (m^2/s). When both agents saw the same state, a pair's two allowances sum to b_ij.
float64[] neighbour_bounds
float64[] neighbour_allowances
# Nominal velocity ubar_i and chosen command u_i (m/s); z is 0.
geometry_msgs/Vector3 nominal
geometry_msgs/Vector3 command
# STATUS_OPTIMAL: exact QP solved; STATUS_RELAXED: QP infeasible, relaxed keeping every
# row of a pair inside its buffer (b_ij < 0) hard; STATUS_RELAXED_ALL: QP infeasible,
# every row softened; STATUS_STALE: own observation stale, zero command.
uint8 status
# Wall time spent in the decision (microseconds).
float64 solve_time_us
# The method this decision was made with, so that a recording alone tells how to
# recompute it: share rule (gated, paper, equal) and its gate l0 (m^2/s), split
# (relclip, world, relative), relaxation (staged, uniform), CVaR level alpha, loss
# offset c, and sensing range (m; 0 = full observation).
string allocation
float64 share_gate
string split
string relaxation
float64 alpha
float64 c
float64 sensing_range
# What this decision observed besides the recorded state at header.stamp, so that a
# recording alone recomputes it (all empty in a lockstep run without message loss whose
# specifications are the scenario's): the agents observed from a sample of another stamp
# (message loss, realtime), that sample's stamp, and whether it was taken as stale (kept
# where last seen, its noise covariance raised by u_max^2 I);
string[] observed_ids
builtin_interfaces/Time[] observed_stamps
bool[] observed_stale
# the agents (this one included) whose specification used is a published one that
# differs from the scenario's, and the header stamp of that /<agent>/spec message;
string[] spec_ids
builtin_interfaces/Time[] spec_stamps
# the scenario's agents not observed at all (not yet heard from).
string[] unobserved_ids
