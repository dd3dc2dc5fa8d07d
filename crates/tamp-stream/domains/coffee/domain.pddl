; The coffee task of thesis ch. 3 §3.4.6 (spec §4.7): serve a cup of coffee with cream and
; sugar, stirred, standing on the coaster (a block) that has been pushed to the table edge.
; Seven ordinary operators (move, push, pick, place, fill, dump, stir, plus move-holding and
; stack) and the two learned primitives (pour, scoop) whose parameters come from streams.
; move and move-holding clear CanMove and every other action sets it, so two moves never
; follow each other. Every action costs 1. Gripper poses are either free poses (where the
; empty gripper starts an action: q0, grasp approaches, pushes) or hold poses of an object and
; grasp (where an action with that object held starts or ends); motions connect free poses,
; motions holding ?o with ?g connect hold poses of (?o, ?g). This keeps the number of motion
; stream instances linear in the number of poses per object instead of quadratic in all poses.
(define (domain kitchen-coffee)
  (:requirements :strips :equality :negative-preconditions :derived-predicates
                 :existential-preconditions :action-costs)
  (:predicates
    ; types and static facts (from the problem and from streams)
    (gripper ?gr) (cup ?o) (spoon ?s) (stirrer ?s) (block ?b) (graspable ?o) (pourer ?o)
    (pose ?o ?p) (freepose ?gr ?q) (holdpose ?gr ?q ?o ?g) (grasp ?o ?g) (control ?c)
    (tablesupport ?p)
    (cangrasp ?gr ?q ?o ?p ?g ?c) (blocksupport ?o ?p ?b ?pb)
    (motion ?gr ?q ?q2 ?t) (motionh ?gr ?q ?o ?g ?q2 ?t)
    (belowfaucet ?gr ?q ?o ?g)
    (canpour ?gr ?q ?o ?g ?t ?pt ?c)
    (canscoop ?gr ?q ?q2 ?s ?g ?t ?pt ?c)
    (candump ?gr ?q ?q2 ?s ?g ?t ?pt ?c)
    (canstir ?gr ?q ?q2 ?s ?g ?t ?pt ?c)
    (canpush ?gr ?q ?q2 ?b ?p ?p2 ?c)
    (collision ?c ?o ?p)
    ; fluents
    (atpose ?o ?p) (grasped ?o ?g) (empty ?gr) (canmove ?gr) (clear ?b)
    (hascoffee ?o) (hascream ?o) (hassugar ?o) (mixed ?o) (scooped ?s)
    ; derived
    (unsafe ?c) (on ?o ?b))
  (:functions (total-cost))

  ; a control is unsafe when it sweeps through an object where it currently stands
  (:derived (unsafe ?c)
    (exists (?o ?p) (and (collision ?c ?o ?p) (atpose ?o ?p))))
  (:derived (on ?o ?b)
    (exists (?p ?pb) (and (blocksupport ?o ?p ?b ?pb) (atpose ?o ?p) (atpose ?b ?pb))))

  (:action move
    :parameters (?gr ?q ?q2 ?t)
    :precondition (and (motion ?gr ?q ?q2 ?t) (empty ?gr) (canmove ?gr) (atpose ?gr ?q)
                       (not (unsafe ?t)))
    :effect (and (atpose ?gr ?q2) (not (atpose ?gr ?q)) (not (canmove ?gr))
                 (increase (total-cost) 1)))
  (:action move-holding
    :parameters (?gr ?q ?q2 ?o ?g ?t)
    :precondition (and (motionh ?gr ?q ?o ?g ?q2 ?t) (grasped ?o ?g) (canmove ?gr)
                       (atpose ?gr ?q) (not (unsafe ?t)))
    :effect (and (atpose ?gr ?q2) (not (atpose ?gr ?q)) (not (canmove ?gr))
                 (increase (total-cost) 1)))
  (:action pick
    :parameters (?gr ?q ?o ?p ?g ?c)
    :precondition (and (cangrasp ?gr ?q ?o ?p ?g ?c) (tablesupport ?p) (atpose ?o ?p)
                       (atpose ?gr ?q) (empty ?gr) (not (unsafe ?c)))
    :effect (and (grasped ?o ?g) (canmove ?gr) (not (atpose ?o ?p)) (not (empty ?gr))
                 (increase (total-cost) 1)))
  (:action place
    :parameters (?gr ?q ?o ?p ?g ?c)
    :precondition (and (cangrasp ?gr ?q ?o ?p ?g ?c) (tablesupport ?p) (grasped ?o ?g)
                       (atpose ?gr ?q) (not (scooped ?o)) (not (unsafe ?c)))
    :effect (and (atpose ?o ?p) (empty ?gr) (canmove ?gr) (not (grasped ?o ?g))
                 (increase (total-cost) 1)))
  (:action stack
    :parameters (?gr ?q ?o ?p ?g ?b ?pb ?c)
    :precondition (and (cangrasp ?gr ?q ?o ?p ?g ?c) (blocksupport ?o ?p ?b ?pb)
                       (atpose ?b ?pb) (clear ?b) (grasped ?o ?g) (atpose ?gr ?q)
                       (not (unsafe ?c)))
    :effect (and (atpose ?o ?p) (empty ?gr) (canmove ?gr) (not (grasped ?o ?g)) (not (clear ?b))
                 (increase (total-cost) 1)))
  (:action fill
    :parameters (?gr ?q ?o ?g)
    :precondition (and (belowfaucet ?gr ?q ?o ?g) (atpose ?gr ?q) (grasped ?o ?g))
    :effect (and (hascoffee ?o) (canmove ?gr) (increase (total-cost) 1)))
  (:action pour
    :parameters (?gr ?q ?o ?g ?t ?pt ?c)
    :precondition (and (canpour ?gr ?q ?o ?g ?t ?pt ?c) (atpose ?gr ?q) (grasped ?o ?g)
                       (atpose ?t ?pt) (hascream ?o) (not (unsafe ?c)))
    :effect (and (hascream ?t) (not (hascream ?o)) (canmove ?gr) (increase (total-cost) 1)))
  (:action scoop
    :parameters (?gr ?q ?q2 ?s ?g ?t ?pt ?c)
    :precondition (and (canscoop ?gr ?q ?q2 ?s ?g ?t ?pt ?c) (atpose ?gr ?q) (grasped ?s ?g)
                       (atpose ?t ?pt) (hassugar ?t) (not (unsafe ?c)))
    :effect (and (atpose ?gr ?q2) (not (atpose ?gr ?q)) (hassugar ?s) (scooped ?s)
                 (canmove ?gr) (increase (total-cost) 1)))
  (:action dump
    :parameters (?gr ?q ?q2 ?s ?g ?t ?pt ?c)
    :precondition (and (candump ?gr ?q ?q2 ?s ?g ?t ?pt ?c) (atpose ?gr ?q) (grasped ?s ?g)
                       (atpose ?t ?pt) (hassugar ?s) (not (unsafe ?c)))
    :effect (and (atpose ?gr ?q2) (not (atpose ?gr ?q)) (hassugar ?t) (not (hassugar ?s))
                 (not (scooped ?s)) (canmove ?gr) (increase (total-cost) 1)))
  (:action stir
    :parameters (?gr ?q ?q2 ?s ?g ?t ?pt ?c)
    :precondition (and (canstir ?gr ?q ?q2 ?s ?g ?t ?pt ?c) (atpose ?gr ?q) (grasped ?s ?g)
                       (atpose ?t ?pt) (hascoffee ?t) (hascream ?t) (hassugar ?t)
                       (not (unsafe ?c)))
    :effect (and (mixed ?t) (atpose ?gr ?q2) (not (atpose ?gr ?q)) (canmove ?gr)
                 (increase (total-cost) 1)))
  (:action push
    :parameters (?gr ?q ?q2 ?b ?p ?p2 ?c)
    :precondition (and (canpush ?gr ?q ?q2 ?b ?p ?p2 ?c) (atpose ?gr ?q) (atpose ?b ?p)
                       (empty ?gr) (clear ?b) (not (unsafe ?c)))
    :effect (and (atpose ?b ?p2) (not (atpose ?b ?p)) (atpose ?gr ?q2) (not (atpose ?gr ?q))
                 (canmove ?gr) (increase (total-cost) 1))))
