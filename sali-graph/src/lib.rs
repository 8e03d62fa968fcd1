//! SALI's hybrid real/imagined topological memory on top of an exact port of DUET's graph map.
