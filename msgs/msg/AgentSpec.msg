# The static specification of one riskshare agent: what the method assumes every
# other agent can observe. Published by each agent on /<agent>/spec, transient-local.
std_msgs/Header header
# Agent name, as in the scenario (e.g. agent_0).
string name
# Safety radius rho_i (m). The pairwise margin is rho_i + rho_j.
float64 radius
# CBF gain gamma_i (1/s). A pair uses min(gamma_i, gamma_j). For a double integrator
# this is the first-order gain gamma1.
float64 gamma
# Velocity bound (m/s): |u_k| <= u_max on each axis for a single integrator's command,
# |v_k| <= u_max for a double integrator's velocity (v_max).
float64 u_max
# Mean of the Gaussian velocity noise (m/s), x then y.
float64[2] noise_mean
# Covariance of the velocity noise ((m/s)^2), row-major 2x2.
float64[4] noise_cov
# How the agent moves, one of the constants below. A single integrator (x' = u + eps)
# commands a velocity on /<agent>/cmd_vel; a double integrator (x' = v + eps, v' = u)
# commands an acceleration on /<agent>/cmd_accel.
uint8 SINGLE_INTEGRATOR=0
uint8 DOUBLE_INTEGRATOR=1
uint8 dynamics
# Double integrators: acceleration bound a_max (m/s^2), |u_k| <= a_max on each axis.
# 0 for a single integrator.
float64 a_max
# Double integrators: second-order CBF gain gamma2 (1/s); a pair uses the smaller one.
# 0 for a single integrator.
float64 gamma2
# Double integrators: control period dt (s); each acceleration is held for dt.
# 0 for a single integrator.
float64 dt
