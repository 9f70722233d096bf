# One stability evaluation of the SALSA latent propagator M_t = I + A_t,
# made when observation s_t arrived, before the controller acted on it.
std_msgs/Header header          # stamp: when s_t was received
uint64 seq                      # evaluations since the monitor started
int64 episode                   # episode of s_t from its step tag (salsa:<episode>:<step>); -1 if untagged
int64 step                      # step of s_t within that episode; -1 if untagged

# Local stability
float64 spectral_radius         # rho(I + A_t): > 1 means the latent update is locally unstable
float64 spectral_radius_a       # rho(A_t): what the paper's Algorithm 2 computes
float64[] eig_real              # Re of the eigenvalues of I + A_t (descending modulus)
float64[] eig_imag              # Im of the eigenvalues of I + A_t
float64 max_imag                # max |Im lambda(I + A_t)|
string regime                   # stable | oscillatory | unstable (paper Section 3.4)
float64 kreiss                  # discrete Kreiss constant of I + A_t; NaN: not computed at this step; Inf: rho > 1

# Risk
uint8 RISK_OK=0
uint8 RISK_WARN=1
uint8 RISK_ALARM=2
uint8 risk_level
bool at_risk
string detector                 # which detector drives at_risk / risk_level
float64 risk_score              # that detector's score at this step

# Action-space diagnostics
float64 action_spectral_radius  # rho(d a_t / d a_{t-1}) at fixed s_t (basis-free counterpart of rho)
float64 manifold_gap            # ||Enc(Dec(z')) - z'||: how far the update leaves the autoencoder's image
float64[] predicted_action      # a_t the model predicts for s_t and a_{t-1}, environment units
float64[] action_residual       # observed a_t minus predicted a_t (of the previous step; empty until one is seen)
float64 action_residual_norm    # ||action_residual||, NaN until one is seen
float64 chatter                 # share of sign reversals of the action change over the chatter window (1: alternates every step); NaN until the window fills

# Danger: a forecast of the closed loop (policy and plant model) against the safe set
float64 forecast_time_to_exit   # seconds until the forecast leaves the safe set; Inf: inside over the whole horizon; NaN: no forecast at this step
float64 forecast_exit_probability # share of forecast members that leave the safe set within the horizon; NaN: no forecast at this step

# Bookkeeping
float64 compute_time_us         # time spent in the monitor's callback on this report (not the Kreiss worker's)
string model_id                 # id of the loaded model file
uint64 bad_input_count          # rejected messages so far (NaN/Inf, wrong size, ...)
