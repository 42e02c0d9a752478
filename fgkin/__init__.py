"""fgkin: probabilistic inference on discrete factor graphs, numba-accelerated."""

from .chain import ChainResult, chain_inference
from .em import EM, SharedGroup, data_log_likelihood, read_em, read_tab
from .errors import (
                     DataError,
                     EvidenceError,
                     FgkinError,
                     FileFormatError,
                     ModelError,
                     NotFittedError,
                     ParameterError,
                     TableSizeError,
)
from .evidence import Likelihood, States
from .factors import Factor
from .graph import FactorGraph
from .inference import ApproximationWarning, ConvergenceWarning, InferenceResult, Marginals, infer
from .io import read_fg, read_uai, read_uai_evidence, read_uai_marginals, write_fg, write_uai_result
from .learning import count_table, count_tables, fit_tables, learn_factor, table_from_counts
from .selection import bic_n_neurons, fit_som, plot_bic
from .variables import PopulationCode, Variable

__version__ = "0.1.0"

__all__ = [
    "Variable", "PopulationCode", "Factor", "FactorGraph", "infer", "InferenceResult",
    "ConvergenceWarning", "read_fg", "write_fg", "read_uai", "read_uai_evidence",
    "write_uai_result", "read_uai_marginals", "FgkinError", "ModelError", "DataError", "EvidenceError",
    "FileFormatError", "TableSizeError", "NotFittedError", "count_table", "count_tables", "fit_tables", "learn_factor",
    "table_from_counts", "EM", "SharedGroup", "read_em", "read_tab", "bic_n_neurons", "fit_som", "plot_bic",
    "chain_inference", "ChainResult", "data_log_likelihood", "ParameterError", "States", "Likelihood",
    "ApproximationWarning", "Marginals",
]
