"""SSP 1.0 interchange: a scenario's system exported as ``.ssp`` for other
tools, and an ``.ssp`` (or ``.ssd``) from elsewhere read as a scenario."""
from .archive import SSPError, export_ssp, load_ssp, safe_extract, ssp_document, validate_ssp

__all__ = ["SSPError", "export_ssp", "load_ssp", "safe_extract", "ssp_document", "validate_ssp"]
