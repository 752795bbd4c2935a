//! OWNER: control helper. The estimators the reference firmware runs, as pure math.
