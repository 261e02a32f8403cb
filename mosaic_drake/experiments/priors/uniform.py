"""A control: the uniform prior, λ̂_i = 1/n for every module at every tick (no information from the
teacher). Eq. 4 with a uniform λ̂ is Eq. 1, so a learner "imitating" under it runs as it would alone,
on either engine; a study scored with it shows what imitation owes to the observation itself."""

from . import PriorSpec

PRIOR = PriorSpec(name="uniform", help="λ̂ = 1/n, no information from the teacher (a control)",
                  payload=lambda observation, *, dt, min_symbol_duration: None,
                  per_trial=lambda payload, *, dt, sigma, num_modules: None,
                  batch=lambda payload: None)
