"""State estimators on joint currents: filters, datasets, recurrent models, Bayesian optimisation."""
