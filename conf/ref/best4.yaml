# The Validation-selected policies of the source tasks (read-only). Built by source runs.
name: best4
archive: ${archive_dir}/best4
