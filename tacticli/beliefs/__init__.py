"""Class-conditional Gaussian (or Student-t) beliefs per (movement, morphology) pair (DESIGN §5).

Data arrive as one features table: ``X`` (N, D) float, ``y`` (N,) class labels, ``pair`` (N,) pair
ids such as ``"a3@5mm"``. Pairs may have different feature dimensions: the table pads with NaN,
and a pair uses exactly the columns that are not all-NaN among its own rows (``columns(pair)``).
Pairs that share a dimension d are stacked into one :class:`BeliefGroup`, so everything downstream
(likelihoods, confusion matrices) is vectorised over pairs and classes.

Modules: ``statistics`` (sufficient statistics), ``covariance`` (covariance choices),
``densities`` (Student-t predictive, log densities), ``selection`` (auto choice, temperature),
``calibration`` (metrics), ``model`` (:class:`PairBeliefs`), ``tables`` (features tables),
``formats`` (beliefs files, priors).

Estimator (scikit-learn contract)::

    b = PairBeliefs(covariance="shrunk").fit(X, y, pair)        # returns self
    b.partial_fit(X_new, y_new, pair_new)                        # add trials, no refit
    b.update(x, "rough", "a3@5mm")                               # one trial
    b.decay(0.5); b.partial_fit(X_today, y_today, p_today)       # forget old sessions
    b.log_posterior(X_test, "a3@5mm", log_prior=None)            # (N, K), rows logsumexp to 0
    b.groups()                                                    # stacked, for explore.py
    PairBeliefs.from_dict(json.loads(json.dumps(b.to_dict())))   # exact round trip

Sufficient statistics. Per (pair, class) the model keeps the trial count ``n``, the weight sum
``W = Σw``, ``W2 = Σw²`` and weighted moments of ``u = x - c`` about a fixed shift ``c`` (the mean
of the first chunk that class received, for numerical stability): ``S1 = Σw u``, ``S2 = Σw u uᵀ``,
``Q3 = Σw (u∘u) uᵀ``, ``Q4 = Σw (u∘u)(u∘u)ᵀ`` (the last two only feed the Ledoit-Wolf intensity,
which needs fourth moments in each pair's own units).
They are sums, so ``partial_fit``, ``remove`` and ``decay`` are exact updates and agree with a
batch ``fit`` to rounding.

Estimates for class k of pair p (weights are reliability weights: scaling all weights leaves the
covariance unchanged; with unit weights this is the usual ddof=1 sample covariance):

- mean ``μ = c + S1/W``; scatter ``M2 = S2 - W δδᵀ``; covariance ``M2 / (W - W2/W)``.
- ``covariance="full"``: that covariance. ``"diag"``: its diagonal. ``"pooled"``: one covariance
  per pair, ``Σ_k M2_k / Σ_k (W_k - W2_k/W_k)`` (LDA-style, shared by all classes).
  ``"shrunk"``: Ledoit-Wolf in the pair's units (below), with ``s`` from the weighted
  Ledoit-Wolf formula (``sklearn.covariance.ledoit_wolf_shrinkage`` of the standardised features)
  or the float ``shrinkage``.
- A class with one effective sample (n_eff = W²/W2 ≤ 1) has no spread estimate: it takes the
  pair's pooled covariance, or if no class of the pair has two samples, the pair's total covariance
  (all classes together), or if the pair has a single trial, the identity.
- A class with zero samples in a pair takes a broad prior: the pair's grand mean and total
  covariance. Its density overlaps every class, so the pair cannot claim to separate it.
- Units never matter: each pair works in its own units, every feature divided by its pooled
  within-class standard deviation (else total, else 1), computed from the statistics themselves
  (so ``partial_fit`` stays exact and nothing extra is stored). In those units: every covariance
  gets a ridge ``reg`` (i.e. ``reg × diag(variances)`` in the data's units, each feature
  regularised by its own variance), Ledoit-Wolf shrinks towards (mean standardised variance) ×
  I, and the Cholesky factors are taken. Any per-feature affine change of units leaves
  posteriors, choices, temperatures, B̂ and U unchanged (to rounding).
- ``covariance="auto"``: per pair the best of full, diag, pooled, shrunk and the Student-t
  density by cross-validation on the pair's training trials (:mod:`.selection`); the choice and
  every candidate's score are kept. ``calibration="temperature"``: per pair a cross-validated
  temperature T >= 1; :meth:`PairBeliefs.log_posterior` divides log-likelihoods by it
  (:mod:`.calibration` has the metrics: wrong-claim rate at τ, ECE, Brier, reliability).

``density="student"``: the Normal-inverse-Wishart posterior predictive (a multivariate Student-t),
with empirical-Bayes prior hyperparameters per pair: ``μ0`` = the pair's grand mean, ``κ0 =
prior_kappa`` (default 0.1: the prior mean counts as a tenth of a trial), ``ν0 = prior_dof``
(default d + 2, the weakest prior with a finite mean covariance) and ``Ψ0 = (ν0 - d - 1) Σ_base``
so that the prior mean covariance is ``Σ_base`` = the pair's pooled covariance (else total, else
identity). Posterior: ``κn = κ0 + W``, ``νn = ν0 + W``, ``μn = (κ0 μ0 + W x̄)/κn``, ``Ψn = Ψ0 + M2 +
κ0 W/κn (x̄-μ0)(x̄-μ0)ᵀ``; predictive ``t_{νn-d+1}(μn, Ψn (κn+1)/(κn (νn-d+1)))``. Only
``covariance="full"`` or ``"diag"`` (diagonal of the predictive scale) apply. ``means_`` and
``covariances_`` then hold the predictive mean and covariance (scale · ν/(ν-2)), which is what the
Bhattacharyya confusion in :mod:`tacticli.explore` uses (a moment-matched Gaussian).
"""

from tacticli.beliefs.covariance import COVARIANCES, DEFAULT_COVARIANCE
from tacticli.beliefs.densities import DENSITIES
from tacticli.beliefs.formats import BELIEFS_FORMAT, read_beliefs, read_prior, write_beliefs
from tacticli.beliefs.model import BeliefGroup, PairBeliefs
from tacticli.beliefs.selection import CALIBRATIONS, CANDIDATES
from tacticli.beliefs.tables import classify_table, fit_table, session_weights

__all__ = [
    "BELIEFS_FORMAT",
    "CALIBRATIONS",
    "CANDIDATES",
    "COVARIANCES",
    "DEFAULT_COVARIANCE",
    "DENSITIES",
    "BeliefGroup",
    "PairBeliefs",
    "classify_table",
    "fit_table",
    "read_beliefs",
    "read_prior",
    "session_weights",
    "write_beliefs",
]
