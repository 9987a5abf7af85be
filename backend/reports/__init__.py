"""Clinical reports and data exports: PDF, CSV, Parquet, FHIR R4.

Pure builders (docs/architecture.md): plain rows in (``backend.reports.data``), bytes out. Nothing
here touches the database or the web framework; ``backend.services.reports`` gathers the rows.
"""
