"""PDF / CSV / FHIR builders: rows in, bytes out (issue 7)."""
