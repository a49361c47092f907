"""Virtual sensors: MAF (chapter 3), burn duration (§4.3), COV of IMEP (chapter 4)."""
