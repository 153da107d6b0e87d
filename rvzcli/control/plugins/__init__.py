"""The built-in controller plug-ins: one file each, registered under the file's name."""
