-- How a profile's routes are walked and recorded (service/locomotion.py, service/sensor.py;
-- docs/locomotion.md): `locomotion` holds LocomotionParams fields (physical units; NULL:
-- the terrain's default walker), `sensor` SensorParams fields (NULL: no sensor model). Like
-- `params` they are validated when used, so a profile edited by hand into nonsense answers
-- 422 on use. `iia fit locomotion` writes both (and its statistics under fit->'locomotion').
ALTER TABLE iia.param_profile
    ADD COLUMN locomotion jsonb CHECK (locomotion IS NULL OR jsonb_typeof(locomotion) = 'object'),
    ADD COLUMN sensor     jsonb CHECK (sensor IS NULL OR jsonb_typeof(sensor) = 'object');
