"""The Husky reduced-order model (HROM): one rigid body, massless legs, thrust wrench at the COM."""
