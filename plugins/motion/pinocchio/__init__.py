"""The ``pinocchio`` plugin: grasp planning and motion planning for the iiwa 14 cell.

Pinocchio kinematics, pink QP inverse kinematics (qpsolvers), geometric collision checks and
TOPP-RA time parameterisation. Modules: :mod:`.model` (robot model and frames), :mod:`.ik`,
:mod:`.grasp`, :mod:`.collision`, :mod:`.timing`, :mod:`.plan`, :mod:`.plugin`.
"""
