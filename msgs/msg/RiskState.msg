# One agent's decision and its diagnostics. Published by each agent on /<agent>/risk.
# No agent subscribes to another agent's RiskState: it is for people, bags and reports.
uint8 STATUS_OPTIMAL=0
uint8 STATUS_RELAXED=1
uint8 STATUS_STALE=2

# header.stamp is the stamp of the observation this decision answers.
std_msgs/Header header
string name
# Aggregated risk R_i of this agent, as it evaluates it.
float64 risk
# The neighbours this agent observed, with the risk R_j it evaluated for each
# and its own responsibility share w_ij towards each (same order).
string[] neighbour_ids
float64[] neighbour_risks
float64[] neighbour_shares
# Nominal velocity ubar_i and chosen command u_i (m/s); z is 0.
geometry_msgs/Vector3 nominal
geometry_msgs/Vector3 command
# STATUS_OPTIMAL: exact QP solved; STATUS_RELAXED: QP infeasible, relaxation solved;
# STATUS_STALE: own observation stale, zero command.
uint8 status
# Wall time spent in the decision (microseconds).
float64 solve_time_us
