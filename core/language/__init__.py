"""CLEVR-Ref+-style assembly instructions: templates, referring expressions, action phrasings."""
