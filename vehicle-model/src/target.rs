//! OWNER: sensors helper. The moving ground target carrying the coloured mark.
