(define (stream pick-place-2d)
  ; a placement of block ?b inside region ?r
  (:stream sample-pose
    :inputs (?b ?r)
    :domain (placeable ?b ?r)
    :outputs (?p)
    :certified (and (pose ?b ?p) (contained ?b ?p ?r)))
  ; a grasp: horizontal offset of the gripper over the block's top
  (:stream sample-grasp
    :inputs (?b)
    :domain (block ?b)
    :outputs (?g)
    :certified (grasp ?b ?g))
  ; the gripper configuration holding ?b at ?p with grasp ?g
  (:stream inverse-kinematics
    :inputs (?b ?p ?g)
    :domain (and (pose ?b ?p) (grasp ?b ?g))
    :outputs (?q)
    :certified (and (conf ?q) (kin ?b ?q ?p ?g)))
  ; block ?b1 at ?p1 does not overlap block ?b2 at ?p2
  (:stream test-cfree
    :inputs (?b1 ?p1 ?b2 ?p2)
    :domain (and (pose ?b1 ?p1) (pose ?b2 ?p2))
    :certified (cfree ?b1 ?p1 ?b2 ?p2))
  ; travel cost between configurations
  (:function (distance ?q1 ?q2) (and (conf ?q1) (conf ?q2))))
