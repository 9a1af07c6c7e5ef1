"""cell-myplugin: copy this folder to start a cell plugin."""
