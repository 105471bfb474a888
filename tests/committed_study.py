"""The variants committed beside the study (``report.variant``): (folder, scheme,
seed, the one config change the variant makes), checked by the study's tests."""
# the variants committed beside the study (results/city_study): (folder relative to the repository
# root, scheme, seed, the one setting it changes as ``variant_change`` words it)
COMMITTED_VARIANTS = tuple(("results/city_weights_normalised", "location_risk", seed,
                             "model.loss_normalisation: 'batch' -> 'weights'") for seed in (0, 1, 2))
