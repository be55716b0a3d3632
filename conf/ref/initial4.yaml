# The first executable policies of the source tasks (read-only). Built by source runs.
name: initial4
archive: ${archive_dir}/initial4
