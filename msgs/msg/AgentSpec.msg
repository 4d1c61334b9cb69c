# The static specification of one riskshare agent: what the method assumes every
# other agent can observe. Published by each agent on /<agent>/spec, transient-local.
std_msgs/Header header
# Agent name, as in the scenario (e.g. agent_0).
string name
# Safety radius rho_i (m). The pairwise margin is rho_i + rho_j.
float64 radius
# CBF gain gamma_i (1/s). A pair uses min(gamma_i, gamma_j).
float64 gamma
# Velocity bound (m/s): |u_k| <= u_max on each axis.
float64 u_max
# Mean of the Gaussian velocity noise (m/s), x then y.
float64[2] noise_mean
# Covariance of the velocity noise ((m/s)^2), row-major 2x2.
float64[4] noise_cov
