"""Reference methods for CoQuad-Ref."""
