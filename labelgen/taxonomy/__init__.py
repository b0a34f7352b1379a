"""Category name -> reliability class (docs/labels.md section 5): tables, rules, vocabularies."""
from .names import normalize_name
from .taxonomy import Resolution, Taxonomy, default_taxonomy, load_taxonomy
from .vocabulary import read_vocabulary

__all__ = ["Resolution", "Taxonomy", "default_taxonomy", "load_taxonomy", "normalize_name", "read_vocabulary"]
