//! OWNER: control helper. The paper's controllers as pure math.
