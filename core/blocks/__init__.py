"""The block set: seven block types, their colours, names, geometry and symmetries."""
