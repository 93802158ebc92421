"""The paper's experiments (section V) as declarative specs run to CSVs, and the report over them.

`navhd experiment NAME` runs one spec (bringup/config/experiments/NAME.yaml) into
results/NAME/; `navhd report` turns the committed CSVs under results/ into docs/RESULTS.md and its
plots. The CSV files named in `schema` are the only contract between the two: the report reads
nothing else (no model, no bag), so it regenerates byte for byte from a clone.
"""
