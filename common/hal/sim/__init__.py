"""The simulated Phantom Omni: ``plant`` (the device backend: rigid-body dynamics, friction,
stops, encoders), ``environment`` (what pushes on it: obstacles on the slave, the operator's
hand on the master) and ``motion`` (the operator's reference motion).  Importing this
package imports none of them; the registry loads ``plant`` when the backend is chosen."""
