"""Data: the CSV format and its validation, synthetic data sets, output folders.

* :mod:`~granular_hammer.data.schema`: the two CSV files of a data set, their
  validation (errors name file, row and column) and :class:`Dataset`;
* :mod:`~granular_hammer.data.synthetic`: data sets simulated by the model;
* :mod:`~granular_hammer.data.replica`: the shipped synthetic replica campaign;
* :mod:`~granular_hammer.data.results`: the layout of an output folder (what
  ``infer`` and ``compare`` write and ``report``, ``plan`` and ``design`` read);
* :mod:`~granular_hammer.data.shipped`: where the shipped data set lives.

Reading and validating data imports no JAX (``granular-hammer validate`` answers in
a fraction of a second); simulating does.
"""

from granular_hammer.data.schema import (
    DataError,
    Dataset,
    DataWarning,
    load_dataset,
    load_experiments,
    write_dataset,
    write_json,
)

__all__ = ["DataError", "DataWarning", "Dataset", "load_dataset", "load_experiments",
           "write_dataset", "write_json"]
