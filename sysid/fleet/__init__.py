"""The fleet stage: many vehicles' logs -> one identification per vehicle, validated, certified, bundled
(:mod:`sysid.fleet.stage`).  Above deploy: it runs the whole chain per vehicle."""
