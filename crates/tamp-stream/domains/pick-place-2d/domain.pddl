; Continuous 2-D pick and place (a STRIPStream/PDDLStream benchmark shape): blocks rest on a
; 1-D table; a gripper moves between configurations, picks a block with a sampled grasp and
; places it at a sampled pose that collides with no other block. Poses, grasps and
; configurations are stream outputs; the goal asks for blocks inside a region.
(define (domain pick-place-2d)
  (:requirements :strips :equality :negative-preconditions :derived-predicates
                 :existential-preconditions :action-costs)
  (:predicates
    ; static, from the problem and from streams
    (block ?b) (region ?r) (conf ?q) (pose ?b ?p) (grasp ?b ?g) (kin ?b ?q ?p ?g)
    (placeable ?b ?r) (contained ?b ?p ?r) (cfree ?b1 ?p1 ?b2 ?p2)
    ; fluents
    (atpose ?b ?p) (atconf ?q) (holding ?b ?g) (handempty) (canmove)
    ; derived
    (unsafe ?b ?p) (in ?b ?r))
  (:functions (distance ?q1 ?q2) (total-cost))
  (:derived (unsafe ?b ?p)
    (exists (?b2 ?p2) (and (pose ?b ?p) (pose ?b2 ?p2) (not (= ?b ?b2)) (atpose ?b2 ?p2)
                           (not (cfree ?b ?p ?b2 ?p2)))))
  (:derived (in ?b ?r)
    (exists (?p) (and (contained ?b ?p ?r) (atpose ?b ?p))))
  (:action move
    :parameters (?q1 ?q2)
    :precondition (and (conf ?q1) (conf ?q2) (atconf ?q1) (canmove) (not (= ?q1 ?q2)))
    :effect (and (atconf ?q2) (not (atconf ?q1)) (not (canmove))
                 (increase (total-cost) (distance ?q1 ?q2))))
  (:action pick
    :parameters (?b ?p ?g ?q)
    :precondition (and (kin ?b ?q ?p ?g) (atpose ?b ?p) (handempty) (atconf ?q))
    :effect (and (holding ?b ?g) (canmove) (not (atpose ?b ?p)) (not (handempty))
                 (increase (total-cost) 1)))
  (:action place
    :parameters (?b ?p ?g ?q)
    :precondition (and (kin ?b ?q ?p ?g) (holding ?b ?g) (atconf ?q) (not (unsafe ?b ?p)))
    :effect (and (atpose ?b ?p) (handempty) (canmove) (not (holding ?b ?g))
                 (increase (total-cost) 1))))
