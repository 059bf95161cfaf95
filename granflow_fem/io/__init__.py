"""Layer 6, io: everything written or read back: CSV tables, XDMF/HDF5 profile series,
space-time meshes, figures, progress lines and JSON summaries.  Imports the layers below."""
