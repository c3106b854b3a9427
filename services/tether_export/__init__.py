"""`tether export`: a finished run directory as files other tools read: Parquet (pandas,
polars, DuckDB) and MCAP (Foxglove, ROS 2 tooling). Reads only the run directory."""
