"""The generated demo dataset: articulated shapes in several poses."""
